"""What a run writes between chunks: diagnostics every chunk, field snapshots every
``run.snapshot_every`` chunks and at the end, and the checkpoint a restart continues from."""

from __future__ import annotations

import json

import numpy as np

from . import distributed, io, parts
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
    """Writes a run's chunks into its run file ``path`` (created beforehand).

    ``segment``: the run file's part-file segment (:mod:`fluidbed_jax.parts`) when it is written by
    several processes (or was): each process then writes its slabs of the fields into its part file,
    and process 0 the rest; ``None``: one process writes the run file alone."""

    def __init__(self, path, snapshot_every: int, dt: float, time_origin: float, segment: int | None = None):
        self.path = path
        self.snapshot_every = snapshot_every
        self.clock_attr = json.dumps({"dt": dt, "time_origin": time_origin})
        self.segment, self.slot = segment, 0
        self.rank, self.main = distributed.process_index(), distributed.is_main()
        if segment is not None:
            self.layout = parts.segment_layout(path, segment)
            parts.create_part(path, segment, self.rank, self.layout)

    def record(self, scene: Scene, state, chunk_index: int, final: bool, diagnostics: dict) -> None:
        """The diagnostics of the state after chunk ``chunk_index``, its fields where a snapshot is
        due (``final``: the run's last chunk), and its checkpoint with the scene's capacities."""
        t, s = (float(x) for x in clock(state))
        s = int(s)
        if self.main:
            io.append_diagnostics(self.path, t, s, diagnostics)
        every = self.snapshot_every
        if every > 0 and (chunk_index % every == 0 or final):
            self._snapshot(state, t, s)
        self._checkpoint(scene, state)

    def _snapshot(self, state, t: float, s: int) -> None:
        fl = fluid_of(state)
        if self.segment is None:
            io.append_snapshot(self.path, t, s, None if fl is None else fl.vel, None if fl is None else fl.p,
                               particles=particle_snapshot(state))
            return
        parts.append_part_snapshot(self.path, self.segment, self.rank, self.layout, dict(zip(parts.SNAPSHOT_FIELDS, (*fl.vel, fl.p))))
        distributed.barrier("fluidbed-snapshot")
        if self.main:
            parts.append_main_snapshot(self.path, t, s, {k: np.asarray(v) for k, v in (particle_snapshot(state) or {}).items()})

    def _checkpoint(self, scene: Scene, state) -> None:
        arrays = checkpoint_arrays(scene.model, state)
        attrs = {"particle_scene": scene_attrs(scene), "clock": self.clock_attr}
        if self.segment is not None:
            split = {k: arrays.pop(k) for k in parts.CHECKPOINT_FIELDS if k in arrays}
            record = parts.write_part_checkpoint(self.path, self.segment, self.rank, self.slot, self.layout, split)
            attrs["parts"] = json.dumps(record)
            self.slot = 1 - self.slot  # the next checkpoint goes to the other slot: this one stays whole
            distributed.barrier("fluidbed-checkpoint-parts")
        if self.main:
            io.write_checkpoint(self.path, arrays, attrs=attrs)
        distributed.barrier("fluidbed-checkpoint")
