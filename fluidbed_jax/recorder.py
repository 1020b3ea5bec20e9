"""What a run writes between chunks: diagnostics every chunk, field snapshots every
``run.snapshot_every`` chunks and at the end, and the checkpoint a restart continues from."""

from __future__ import annotations

import json

import jax

from . import io
from .scene import Scene, clock, fluid_of, particles_of

# the particle scene's capacities, recorded with each checkpoint: a restart rebuilds the scene with them
SCENE_CAPACITIES = ("skin", "max_neighbours", "cell_capacity", "max_contacts", "max_wall_contacts", "margin_factor")


def _leaf_name(path) -> str:
    return jax.tree_util.keystr(path, simple=True, separator="_")


def state_arrays(state) -> dict:
    """Every leaf of a state by its path name (e.g. ``fluid_vel_0``): the checkpoint contents."""
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    return {_leaf_name(path): leaf for path, leaf in leaves}


def particle_snapshot(state):
    """The spheres' positions, velocities, spins and, where the state has them, forces and torques."""
    kin = particles_of(state)
    if kin is None:
        return None
    out = dict(zip(("particle_position", "particle_velocity", "particle_spin"), kin))
    for name, attr in (("particle_force", "force"), ("particle_torque", "torque")):
        if getattr(state, attr, None) is not None:
            out[name] = getattr(state, attr)
    return out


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
        io.write_checkpoint(self.path, state_arrays(state), attrs={"particle_scene": scene_attrs(scene),
                                                                   "clock": self.clock_attr})
