"""What a run writes between chunks: diagnostics every chunk, field snapshots every
``run.snapshot_every`` chunks and at the end, and the checkpoint a restart continues from."""

from __future__ import annotations

import json

from . import io
from .models import Scene, checkpoint_arrays, clock, fluid_of, model_of_state

# the particle scene's capacities, recorded with each checkpoint: a restart rebuilds the scene with them
SCENE_CAPACITIES = ("skin", "max_neighbours", "cell_capacity", "max_contacts", "max_wall_contacts", "margin_factor")


def state_arrays(state) -> dict:
    """The checkpoint contents: each stored field of the state's model by its stable name
    (:attr:`fluidbed_jax.models.AbstractModel.checkpoint_fields`, e.g. ``u``, ``sphere_position``)."""
    return checkpoint_arrays(model_of_state(state), state)


def particle_snapshot(state):
    """The spheres' positions, velocities, spins and, where the state has them, forces and torques."""
    return model_of_state(state).snapshot(state)


def scene_attrs(scene: Scene) -> str:
    if scene.particles is None:
        return "{}"
    return json.dumps({k: getattr(scene.particles, k) for k in SCENE_CAPACITIES})


class Recorder:
    """Writes a run's chunks into its run file ``path`` (created beforehand)."""

    def __init__(self, path, snapshot_every: int, dt: float, time_origin: float):
        self.path = path
        self.snapshot_every = snapshot_every
        self.clock_attr = json.dumps({"dt": dt, "time_origin": time_origin})

    def record(self, scene: Scene, state, chunk_index: int, final: bool, diagnostics: dict) -> None:
        """The diagnostics of the state after chunk ``chunk_index``, its fields where a snapshot is
        due (``final``: the run's last chunk), and its checkpoint with the scene's capacities."""
        t, s = (float(x) for x in clock(state))
        s = int(s)
        io.append_diagnostics(self.path, t, s, diagnostics)
        every = self.snapshot_every
        if every > 0 and (chunk_index % every == 0 or final):
            fl = fluid_of(state)
            io.append_snapshot(self.path, t, s, None if fl is None else fl.vel, None if fl is None else fl.p,
                               particles=particle_snapshot(state))
        io.write_checkpoint(self.path, checkpoint_arrays(scene.model, state), attrs={"particle_scene": scene_attrs(scene),
                                                                   "clock": self.clock_attr})
