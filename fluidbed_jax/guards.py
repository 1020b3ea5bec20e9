"""Run-time guards: what the run driver checks after each chunk, and what it then does.

A guard reads a :class:`Chunk` (the chunk's start and end states, its diagnostics and the fields that
went non-finite) and returns a :class:`Verdict`: go on, redo the chunk from its start with grown
particle capacities, or stop the run with a message that names the step and the quantity. The driver
(:func:`fluidbed_jax.simulate.run`) asks the guards of :data:`GUARDS` in order and acts on the first
verdict that is not :data:`CONTINUE`; the run file then keeps every chunk before the one refused.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import numpy as np

from .config import CFL_CEILING
from .particles import did_escape, did_overflow, overflow_reasons
from .particles.state import OVERFLOW_BITS
from .scene import clock

# A free sphere's largest overlap / d beyond which a run stops: config validation refuses a contact
# duration that lets a 1 m/s impact overlap 5 % of d; 10 % means impacts of ~2 m/s or more, where the
# soft contact no longer approximates the hard-sphere collision it stands for.
OVERLAP_CEILING = 0.10
# the capacity bits worth growing when the chunk also went non-finite: the skin and margin bits of a
# non-finite state say nothing
_CAPACITY_BITS = ("cell_capacity", "max_neighbours", "max_contacts", "max_wall_contacts", "device_spheres")


class Verdict(NamedTuple):
    action: str  # "continue", "redo" or "stop"
    message: str = ""
    grown: object = None  # "redo": the particle state whose overflow bits say what to grow
    factor: float = 1.5  # "redo": the capacities' growth factor


CONTINUE = Verdict("continue")


@dataclasses.dataclass
class Chunk:
    """One chunk's outcome, as the guards read it.

    ``model``: the scene's model (:mod:`fluidbed_jax.models`), which finds the particle state;
    ``bad``: the fields that went non-finite; ``diagnostics``: the end state's (``None`` if ``bad``);
    ``replay_nonfinite`` and ``replay_cfl``: step-by-step replays from ``old`` that find the first bad
    step (:func:`fluidbed_jax.simulate._find_bad_step`, ``_find_cfl_step``); ``redo``: how often this
    chunk was already redone, ``max_redo`` how often it may be.
    """

    model: object
    old: object
    new: object
    params: object
    first_step: int
    steps: int
    fluid: bool
    bad: list
    diagnostics: dict | None
    redo: int
    max_redo: int
    replay_nonfinite: Callable
    replay_cfl: Callable

    @property
    def particles(self):
        return self.model.particle_state(self.new)

    @property
    def overflowed(self) -> bool:
        return self.particles is not None and bool(did_overflow(self.particles))

    @property
    def gas_unstable(self) -> bool:
        return bool(self.bad) or (self.fluid and self.diagnostics["cfl"] > CFL_CEILING)

    @property
    def span(self) -> str:
        return f"steps {self.first_step}..{self.first_step + self.steps}"

    @property
    def kept(self) -> str:
        return f"The run file keeps everything up to step {self.first_step}"

    def also(self) -> str:
        """What a stop's message adds: an overflow in the same chunk, and the reallocations before it."""
        after = f" after {self.redo} reallocation(s) of the particle capacities" if self.redo else ""
        if self.overflowed:
            return f"; the particle step overflowed too ({', '.join(overflow_reasons(self.particles))}){after}"
        return f";{after}" if self.redo else ""


def capacities(chunk: Chunk) -> Verdict:
    """A static capacity (neighbours, contacts, cells) was too small: grow it from the chunk's start
    and redo the chunk, at most ``max_redo`` times.

    An overflow is redone first even when the chunk also went non-finite: from the step a capacity
    overflows, contacts are lost, spheres run into each other and can drive the gas unstable within
    the same chunk (the counts of a non-finite state are lost too, so the capacities then grow
    faster). A gas that goes unstable with capacities that hold is reported by the guards after this."""
    if not chunk.overflowed:
        return CONTINUE
    ps, unstable = chunk.particles, chunk.gas_unstable
    grow = ps
    if unstable:
        keep = sum(OVERFLOW_BITS[k] for k in _CAPACITY_BITS)
        grow = dataclasses.replace(ps, overflow=ps.overflow & keep)
    if did_overflow(grow) and chunk.redo < chunk.max_redo:
        message = f"{chunk.span} redone with larger particle capacities ({', '.join(overflow_reasons(grow))})"
        return Verdict("redo", message, grow, 2.0 if unstable else 1.5)
    if not unstable:
        return Verdict("stop", f"{chunk.span}: the particle step still overflows ({', '.join(overflow_reasons(ps))}) "
                               f"after {chunk.max_redo} reallocations; the run file keeps everything up to step {chunk.first_step}")
    return CONTINUE


def finite(chunk: Chunk) -> Verdict:
    """A field went NaN or infinite: the replay names the first step and the fields."""
    if not chunk.bad:
        return CONTINUE
    s, fields = chunk.replay_nonfinite()
    return Verdict("stop", f"non-finite {', '.join(fields)} at step {s} (t = {float(clock(chunk.old)[0]):.6g} s + ...)"
                           f"{chunk.also()}; the run file keeps everything up to step {chunk.first_step} and its checkpoint")


def inside(chunk: Chunk) -> Verdict:
    """A sphere left the box, or came within the kernel's reach of the outflow face."""
    ps = chunk.particles
    if ps is None or not did_escape(ps):
        return CONTINUE
    ids = np.flatnonzero(np.asarray(ps.escaped))
    return Verdict("stop", f"sphere(s) {ids[:10].tolist()} left the box or came within the immersed-boundary kernel's reach "
                           f"of the outflow face during {chunk.span}; give the bed more room before the "
                           f"outflow, or set particles.top_sieve = true (a mesh that holds the spheres back; it may be added "
                           f"with --restart). {chunk.kept}")


def cfl(chunk: Chunk) -> Verdict:
    """The advective CFL number passed the ceiling: the step is unstable before NaNs appear."""
    d = chunk.diagnostics
    if not (chunk.fluid and d["cfl"] > CFL_CEILING):
        return CONTINUE
    first, cfl1, umax1 = chunk.replay_cfl()
    return Verdict("stop", f"CFL number {d['cfl']:.3g} > {CFL_CEILING} at step {int(clock(chunk.new)[1])} (max |u| = "
                           f"{d['max_velocity']:.3g} m/s; first above {CFL_CEILING} at step {first}: CFL {cfl1:.3g}, max |u| = "
                           f"{umax1:.3g} m/s){chunk.also()}: the time step is unstable for this flow; reduce run.dt (it may "
                           f"change with --restart). {chunk.kept}")


def overlap(chunk: Chunk) -> Verdict:
    """Two spheres overlapped by more than :data:`OVERLAP_CEILING` of the diameter: contacts too soft."""
    d = chunk.diagnostics
    if not d.get("max_overlap", 0.0) > OVERLAP_CEILING:
        return CONTINUE
    return Verdict("stop", f"sphere overlap {100 * d['max_overlap']:.3g} % of the diameter during {chunk.span} "
                           f"(> {100 * OVERLAP_CEILING:g} %; max sphere speed {d['particle_max_speed']:.3g} m/s): the contacts are "
                           f"too soft for these impact speeds; raise collisions.substeps or reduce run.dt. {chunk.kept}")


GUARDS = (capacities, finite, inside, cfl, overlap)


def judge(chunk: Chunk, guards=GUARDS) -> Verdict:
    """The first verdict of ``guards`` that is not :data:`CONTINUE`."""
    for guard in guards:
        verdict = guard(chunk)
        if verdict.action != "continue":
            return verdict
    return CONTINUE
