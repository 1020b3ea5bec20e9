"""Run configuration: TOML (SI units) -> typed, frozen, validated objects.

Every error is a :class:`ConfigError` whose message names the key, the value and what is allowed;
the CLI prints it and exits with status 2. ``configs/reference.toml`` documents every key.

Python use::

    cfg = load_config("configs/demo.toml")            # or load_config({...}) from a dict
    cfg2 = cfg.replace({"fluid.viscosity": 2e-5})      # dotted keys, re-validated
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path
from typing import Literal

from .grid import BC_KINDS, FACE_NAMES, INFLOW, OUTFLOW, PERIODIC, Grid, dct_fft_applicable
from .tables import DIRECT_RETRACTION, KERNEL_SUPPORT, calibrated_retraction


class ConfigError(ValueError):
    """A config key has a bad value. The message names the key, the value and what is allowed."""


@dataclasses.dataclass(frozen=True)
class RunSection:
    name: str = "run"
    steps: int = 1000
    dt: float = 1e-5
    chunk: int = 100
    snapshot_every: int = 1
    precision: Literal["float32", "float64"] = "float32"
    output: str = ""
    model: Literal["dns", "cfd-dem"] = "dns"
    devices: int = 1  # per process
    shard_axis: Literal["x", "y"] = "x"
    processes: int = 1  # local processes fluidbed run starts (fluidbed_jax.distributed)

    def check(self) -> None:
        for key in ("steps", "dt", "chunk"):
            _positive(f"run.{key}", getattr(self, key))
        for key in ("devices", "processes"):
            if not isinstance(getattr(self, key), int) or getattr(self, key) < 1:
                raise ConfigError(f"run.{key} = {getattr(self, key)!r}: must be >= 1 (a whole number)")
        if self.snapshot_every < 0:
            raise ConfigError(f"run.snapshot_every = {self.snapshot_every}: must be >= 0 (0 = no field snapshots)")
        if self.output and not self.output.endswith((".h5", ".nc")):
            raise ConfigError(f"run.output = {self.output!r}: must end with .h5 or .nc")


@dataclasses.dataclass(frozen=True)
class DomainSection:
    size: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cells: tuple[int, int, int] = (16, 16, 16)

    def check(self) -> None:
        _positive("domain.size", self.size)
        _positive("domain.cells", self.cells)
        if min(self.cells) < 2:
            raise ConfigError(f"domain.cells = {list(self.cells)}: need at least 2 cells along every axis")
        if not all(math.isfinite(L / n) and L / n >= 1e-300 for L, n in zip(self.size, self.cells)):
            raise ConfigError(f"domain.size = {list(self.size)} over domain.cells = {list(self.cells)}: the grid spacing "
                              "underflows or is not finite; give sizes in m of a physical box")


@dataclasses.dataclass(frozen=True)
class BoundarySection:
    x_lo: str = PERIODIC
    x_hi: str = PERIODIC
    y_lo: str = PERIODIC
    y_hi: str = PERIODIC
    z_lo: str = PERIODIC
    z_hi: str = PERIODIC
    inflow_velocity: float = 0.0
    inflow_ramp_time: float = 0.0

    @property
    def kinds(self) -> tuple:
        """The six faces' kinds, x_lo first."""
        return tuple(getattr(self, face) for face in FACE_NAMES)

    def check(self) -> None:
        for face, kind in zip(FACE_NAMES, self.kinds):
            if kind not in BC_KINDS:
                raise ConfigError(f"boundary.{face} = {kind!r}: must be one of {', '.join(BC_KINDS)}")
        for axis, lo, hi in zip("xyz", self.kinds[::2], self.kinds[1::2]):
            if (lo == PERIODIC) != (hi == PERIODIC):
                raise ConfigError(
                    f"boundary.{axis}_lo = {lo!r}, boundary.{axis}_hi = {hi!r}: periodic must be set on both faces of an axis or on neither"
                )
        kinds = self.kinds
        if INFLOW in kinds and OUTFLOW not in kinds:
            raise ConfigError("boundary: an 'inflow' face needs an 'outflow' face (mass entering the box must leave it)")
        if INFLOW in kinds and self.inflow_velocity <= 0:
            raise ConfigError(f"boundary.inflow_velocity = {self.inflow_velocity}: must be > 0 with an 'inflow' face")
        if self.inflow_ramp_time < 0:
            raise ConfigError(f"boundary.inflow_ramp_time = {self.inflow_ramp_time}: must be >= 0 s (0 = impulsive start)")
        if INFLOW not in kinds and self.inflow_velocity != 0:
            raise ConfigError(f"boundary.inflow_velocity = {self.inflow_velocity}: set but no face is 'inflow'")


@dataclasses.dataclass(frozen=True)
class FluidSection:
    enabled: bool = True
    density: float = 1.2
    viscosity: float = 1.8e-5
    body_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hold_mean_velocity: bool = False
    mean_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def check(self) -> None:
        _positive("fluid.density", self.density)
        _positive("fluid.viscosity", self.viscosity)
        if not self.hold_mean_velocity and any(v != 0.0 for v in self.mean_velocity):
            raise ConfigError(f"fluid.mean_velocity = {list(self.mean_velocity)}: set but fluid.hold_mean_velocity is false")


@dataclasses.dataclass(frozen=True)
class InitialSection:
    kind: Literal["rest", "uniform", "taylor-green"] = "rest"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: float = 1.0


@dataclasses.dataclass(frozen=True)
class ParticlesSection:
    count: int = 0
    diameter: float = 1e-3
    density: float = 1000.0
    motion: Literal["fixed", "prescribed", "free"] = "free"
    init: Literal["lattice", "random", "file", "packed"] = "lattice"
    positions_file: str = ""
    region: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    lattice_spacing: float = 1.15
    expand: float = 1.0
    packing_restitution: float = 0.5
    packing_friction: float = 0.1
    top_sieve: bool = False
    sieve_gap: float = 0.0  # grid spacings from the outflow face to the sieve; 0: the least, sieve_gap()
    hold_mean_velocity: bool = False
    seed: int = 0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    restitution: float = 0.97
    friction: float = 0.1
    tangential_restitution: float = 0.33
    wall_restitution: float = -1.0
    wall_friction: float = -1.0
    wall_tangential_restitution: float = -2.0

    def check(self) -> None:
        """The section's own values (no spheres, count = 0: nothing else is read)."""
        if self.count < 0:
            raise ConfigError(f"particles.count = {self.count}: must be >= 0 (0 = no spheres)")
        if self.count == 0:
            return
        for key in ("diameter", "density", "lattice_spacing"):
            _positive(f"particles.{key}", getattr(self, key))
        if not 1.0 <= self.expand <= 4.0:
            raise ConfigError(f"particles.expand = {self.expand}: must be in [1, 4] (1 = the initial bed as placed)")
        self._check_contact_values()
        if self.init == "file" and not self.positions_file:
            raise ConfigError("particles.init = 'file': set particles.positions_file (.npy, or text with 3 columns)")
        if self.init == "file" and not Path(self.positions_file).is_file():
            raise ConfigError(f"particles.positions_file = {self.positions_file!r}: not found (a relative path, like "
                              f"run.output, is taken from the working directory, here {Path.cwd()})")
        if self.sieve_gap and not self.top_sieve:
            raise ConfigError(f"particles.sieve_gap = {self.sieve_gap:g}: needs particles.top_sieve = true")

    def _check_contact_values(self) -> None:
        if not 0.0 < self.packing_restitution <= 1.0:
            raise ConfigError(f"particles.packing_restitution = {self.packing_restitution}: must be in (0, 1]")
        if self.packing_friction < 0:
            raise ConfigError(f"particles.packing_friction = {self.packing_friction}: must be >= 0")
        if not 0.0 < self.restitution <= 1.0:
            raise ConfigError(f"particles.restitution = {self.restitution}: must be in (0, 1]")
        if self.friction < 0:
            raise ConfigError(f"particles.friction = {self.friction}: must be >= 0")
        if not -1.0 <= self.tangential_restitution <= 1.0:
            raise ConfigError(f"particles.tangential_restitution = {self.tangential_restitution}: must be in [-1, 1]")
        if self.wall_restitution != -1.0 and not 0.0 < self.wall_restitution <= 1.0:
            raise ConfigError(f"particles.wall_restitution = {self.wall_restitution}: must be in (0, 1] (or -1: as particles)")
        if self.wall_friction != -1.0 and self.wall_friction < 0:
            raise ConfigError(f"particles.wall_friction = {self.wall_friction}: must be >= 0 (or -1: as particles)")
        if self.wall_tangential_restitution != -2.0 and not -1.0 <= self.wall_tangential_restitution <= 1.0:
            raise ConfigError(f"particles.wall_tangential_restitution = {self.wall_tangential_restitution}: must be in [-1, 1] "
                              "(or -2: as particles)")


@dataclasses.dataclass(frozen=True)
class IBSection:
    kernel: Literal["roma3", "peskin4"] = "roma3"
    # "carried": the last step's marker forces enter the predictor (steady force free of dt);
    # "direct": Uhlmann's direct forcing with no memory (ib.iterations passes)
    scheme: Literal["carried", "direct"] = "carried"
    # grid spacings; a config without the key gets default_retraction (calibrated for "carried")
    retraction: float = 0.3
    iterations: int = 3
    markers: int = 0
    # how markers and grid exchange values: XLA's gather/scatter, or compiled host loops on a CPU
    transfer: Literal["xla", "host"] = "xla"

    def check(self) -> None:
        if not 0.0 <= self.retraction <= 1.0:
            raise ConfigError(f"ib.retraction = {self.retraction}: must be in [0, 1] grid spacings")
        if not 1 <= self.iterations <= 20:
            raise ConfigError(f"ib.iterations = {self.iterations}: must be in [1, 20]")
        if self.markers < 0:
            raise ConfigError(f"ib.markers = {self.markers}: must be >= 0 (0 = automatic)")
        if self.transfer == "host":
            import importlib.util

            if importlib.util.find_spec("numba") is None:
                raise ConfigError("ib.transfer = 'host': needs numba, which is not installed (pip install 'fluidbed_jax[host]'); "
                                  "allowed without it: 'xla'")


@dataclasses.dataclass(frozen=True)
class CollisionsSection:
    substeps: int = 10
    contact_substeps: int = 10
    search: Literal["auto", "cells", "all", "none"] = "auto"

    def check(self) -> None:
        if self.substeps < 1:
            raise ConfigError(f"collisions.substeps = {self.substeps}: must be >= 1")
        if self.contact_substeps < 4:
            raise ConfigError(f"collisions.contact_substeps = {self.contact_substeps}: must be >= 4")


@dataclasses.dataclass(frozen=True)
class CFDDEMSection:
    """The unresolved model (``model = "cfd-dem"``): the gas on ``domain.cells`` (coarse cells)."""

    closure: str = "beetstra"
    drag_scale: float = 1.0
    # coefficients (a0, a1, a2) of exp(a0 + a1 (1 - eps) + a2 T*) on the closure's drag (fluidbed calibrate)
    correction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mapping: Literal["trilinear", "pcm", "gaussian"] = "trilinear"
    smoothing_length: float = 0.0


@dataclasses.dataclass(frozen=True)
class NumericsSection:
    viscous: Literal["explicit", "crank-nicolson"] = "explicit"
    poisson: Literal["auto", "dense", "fft", "dct-fft"] = "auto"
    max_cfl: float = 0.5
    velocity_scale: float = 0.0

    def check(self) -> None:
        _positive("numerics.max_cfl", self.max_cfl)
        if self.max_cfl > CFL_CEILING:
            raise ConfigError(f"numerics.max_cfl = {self.max_cfl}: must be <= {CFL_CEILING}")
        if self.velocity_scale < 0:
            raise ConfigError(f"numerics.velocity_scale = {self.velocity_scale}: must be >= 0 (0 = estimate)")


_SECTIONS = {
    "run": RunSection,
    "domain": DomainSection,
    "boundary": BoundarySection,
    "fluid": FluidSection,
    "initial": InitialSection,
    "particles": ParticlesSection,
    "ib": IBSection,
    "collisions": CollisionsSection,
    "numerics": NumericsSection,
    "cfd_dem": CFDDEMSection,
}

# Explicit Adams–Bashforth 2 is stable for real negative eigenvalues z = lambda dt in [-1, 0]; the
# 7-point Laplacian's most negative eigenvalue is -4 sum(1/h^2), hence nu dt sum(1/h^2) <= 1/4.
VISCOUS_LIMIT_AB2 = 0.25
# Free resolved spheres: the inner-fluid term rho_f V_p dv/dt uses the previous step's acceleration and
# is cancelled by the inner fluid's share of the IB force (coupled.py), which keeps the coupling stable
# far below the rho_p / rho_f ~ 1.2 of Uhlmann's (2005) form; measured bounded and accurate down to the
# lowest ratio of the stability map (a settling sphere, benchmarks/stability.py --part density).
MIN_FREE_DENSITY_RATIO = 1.02
# Hard limit of the advective CFL number dt sum(|u_a|/h_a) accepted at all (AB2 + central differences
# need well below 1; the default max_cfl is 0.5).
CFL_CEILING = 1.0
# particles.top_sieve: the mesh sits sieve_gap() grid spacings below the outflow face, so that the
# kernel support of a sphere resting on it (R - r_d h + W h / 2, W the kernel width) stays at least
# h / 2 of contact overlap clear of the outflow guard (coupled.py): at least 2 h
def sieve_gap(kernel_width: int, retraction: float) -> float:
    return max(2.0, 0.5 * kernel_width - retraction + 0.5)


@dataclasses.dataclass(frozen=True)
class Config:
    run: RunSection = RunSection()
    domain: DomainSection = DomainSection()
    boundary: BoundarySection = BoundarySection()
    fluid: FluidSection = FluidSection()
    initial: InitialSection = InitialSection()
    particles: ParticlesSection = ParticlesSection()
    ib: IBSection = IBSection()
    collisions: CollisionsSection = CollisionsSection()
    numerics: NumericsSection = NumericsSection()
    cfd_dem: CFDDEMSection = CFDDEMSection()
    # (section, key) pairs that the file did not give and that were derived from other keys
    # (ib.retraction, calibrated at the config's d/h): ``replace`` derives them again
    derived: frozenset = dataclasses.field(default=frozenset(), compare=False, repr=False)

    @property
    def is_cfd_dem(self) -> bool:
        return self.run.model == "cfd-dem"

    def to_dict(self) -> dict:
        out = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
        return out

    def replace(self, overrides: dict) -> "Config":
        """A new, re-validated config with dotted-key overrides, e.g. ``{"fluid.viscosity": 2e-5}``.
        A key the file did not give and that was derived (the calibrated ``ib.retraction``) is derived
        again from the new values, unless the overrides set it."""
        d = self.to_dict()
        for section, key in self.derived:
            if f"{section}.{key}" not in overrides:
                del d[section][key]
        for key, value in overrides.items():
            parts = key.split(".")
            if len(parts) != 2 or parts[0] not in d:
                raise ConfigError(f"override key {key!r}: expected 'section.key' with section one of {sorted(d)}")
            d[parts[0]][parts[1]] = value
        return from_dict(d)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def spacing(self) -> tuple[float, float, float]:
        return tuple(L / n for L, n in zip(self.domain.size, self.domain.cells))

    @property
    def bc(self):
        b = self.boundary
        return ((b.x_lo, b.x_hi), (b.y_lo, b.y_hi), (b.z_lo, b.z_hi))

    def velocity_scale(self) -> float:
        """Velocity used for the stability check before the run, m/s.

        ``numerics.velocity_scale`` if set; otherwise the largest of the inflow velocity, the initial
        velocity, and the laminar channel centreline speed ``|f| H^2 / (8 nu)`` a body force ``f`` drives
        between the closest pair of walls ``H`` (a periodic box without walls: ``|f| * steps * dt``).
        """
        if self.numerics.velocity_scale > 0:
            return self.numerics.velocity_scale
        init = self.initial
        u_init = math.sqrt(sum(v * v for v in init.velocity)) if init.kind == "uniform" else 0.0
        if init.kind == "taylor-green":
            u_init = init.amplitude
        f = math.sqrt(sum(v * v for v in self.fluid.body_force))
        nu = self.fluid.viscosity / self.fluid.density
        bounded = [L for L, pair in zip(self.domain.size, self.bc) if pair[0] != PERIODIC]
        if f > 0:
            u_force = f * min(bounded) ** 2 / (8.0 * nu) if bounded else f * self.run.steps * self.run.dt
        else:
            u_force = 0.0
        u_mean = math.sqrt(sum(v * v for v in self.fluid.mean_velocity)) if self.fluid.hold_mean_velocity else 0.0
        u = max(abs(self.boundary.inflow_velocity), u_init, u_force, u_mean)
        if self.particles.count > 0 and self.fluid.enabled:
            # gas accelerates through the pores of a bed (interstitial speed U0/eps ~ 2.5 U0 at eps = 0.4)
            u *= 2.5
        return u

    @property
    def has_particles(self) -> bool:
        return self.particles.count > 0

    def particle_region(self):
        """The ``particles.region`` box ``(lo, hi)``: the spheres' box (:meth:`particle_box`) where it
        is left zero."""
        r = self.particles.region
        if all(v == 0.0 for v in r):
            return (0.0, 0.0, 0.0), self.particle_box()
        return tuple(r[:3]), tuple(r[3:])

    def particle_box(self) -> tuple:
        """The box the spheres live in: the domain, shortened below each outflow face by
        :func:`sieve_gap` grid spacings where ``particles.top_sieve`` puts a particle-retaining
        mesh there (a wall for the spheres, none for the gas)."""
        size = list(self.domain.size)
        if self.particles.top_sieve and self.fluid.enabled:
            gap = self.particles.sieve_gap or sieve_gap(KERNEL_SUPPORT[self.ib.kernel], self.ib.retraction)
            for a, (lo, hi) in enumerate(self.bc):
                if hi == "outflow":
                    size[a] -= gap * self.spacing[a]
        return tuple(size)

    def stability(self) -> dict:
        h = self.spacing
        nu = self.fluid.viscosity / self.fluid.density
        U = self.velocity_scale()
        dt = self.run.dt
        cfl = dt * U * sum(1.0 / x for x in h)
        visc = nu * dt * sum(1.0 / (x * x) for x in h)
        return {"velocity_scale": U, "cfl": cfl, "viscous_number": visc}


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        return f"a list of {len(args)} {args[0].__name__}s"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}[tp]


def _coerce(key: str, value, tp):
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{key} = {value!r}: must be {_type_name(tp)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} = {value!r}: must be {_type_name(tp)}")
        return tuple(_coerce(f"{key}[{i}]", v, t) for i, (v, t) in enumerate(zip(value, args)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} = {value!r}: must be a number")
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r}: must be finite")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r}: must be an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: must be a string")
        return value
    raise TypeError(tp)  # pragma: no cover - schema bug


def _positive(key, value):
    vals = value if isinstance(value, tuple) else (value,)
    if any(v <= 0 for v in vals):
        raise ConfigError(f"{key} = {_plain(value)!r}: must be > 0")


def from_dict(data: dict) -> Config:
    """Build and validate a :class:`Config` from a nested dict (the parsed TOML)."""
    if not isinstance(data, dict):
        raise ConfigError(f"config must be a table of sections, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}]: allowed sections are {', '.join(_SECTIONS)}")
    sections = {}
    for name, cls in _SECTIONS.items():
        raw = data.get(name, {})
        if not isinstance(raw, dict):
            raise ConfigError(f"[{name}] must be a table, got {raw!r}")
        hints = typing.get_type_hints(cls)
        fields = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(raw) - fields)
        if bad:
            raise ConfigError(f"{name}.{bad[0]}: unknown key; allowed keys in [{name}] are {', '.join(sorted(fields))}")
        values = {k: _coerce(f"{name}.{k}", v, hints[k]) for k, v in raw.items()}
        sections[name] = cls(**values)
    cfg = Config(**sections)
    if "retraction" not in data.get("ib", {}):
        cfg = dataclasses.replace(cfg, ib=dataclasses.replace(cfg.ib, retraction=default_retraction(cfg)),
                                  derived=frozenset({("ib", "retraction")}))
    _check(cfg)
    return cfg


# keys added to the schema with a default that is not what the code did before them: the value a
# stored config (a run file's) that lacks the key was run with
STORED_ABSENT: dict[tuple[str, str], object] = {
    ("ib", "scheme"): "direct",  # runs made before the carried scheme used direct forcing
}


def default_retraction(cfg: Config) -> float:
    """``ib.retraction`` where a config gives none: for the carried scheme the value calibrated at the
    config's ``d/h`` (:mod:`fluidbed_jax.ib.retraction`; a ``d/h`` or kernel outside the table is
    refused by name), for the direct scheme 0.3 (Breugem 2012)."""
    if cfg.ib.scheme == "direct" or not (cfg.has_particles and cfg.fluid.enabled and not cfg.is_cfd_dem):
        return DIRECT_RETRACTION
    try:
        cfg.domain.check()
    except ConfigError:
        return DIRECT_RETRACTION  # refused with its own message by the checks that follow
    h = cfg.spacing
    ratio = cfg.particles.diameter / h[0]
    if max(h) - min(h) > 1e-6 * max(h) or ratio < 4.0 or cfg.particles.diameter >= min(cfg.domain.size):
        return DIRECT_RETRACTION  # refused with its own message by the checks that follow
    try:
        return calibrated_retraction(ratio, cfg.ib.kernel)
    except ValueError as e:
        raise ConfigError(f"ib.retraction not given, so calibrated from particles.diameter and domain.cells: {e}") from None


# The checks that span sections and belong to one model (the immersed boundary's resolution, the
# CFD-DEM gas cells, closure and explicit drag): :mod:`fluidbed_jax.models` registers one entry that
# runs the config's model's ``check`` (the models import the physics those checks need; this module
# imports none). The package's ``__init__`` imports the models, so the entry is there whenever a
# config is loaded through ``fluidbed_jax``.
MODEL_CHECKS: list = []


def _check_particles(cfg: Config) -> None:
    """The spheres against the box, the grid and the gas (the section's own values: ParticlesSection.check)."""
    pt = cfg.particles
    if pt.count == 0:
        return
    if pt.diameter >= min(cfg.domain.size):
        raise ConfigError(f"particles.diameter = {pt.diameter:g} m: must be smaller than the box's shortest side "
                          f"({min(cfg.domain.size):g} m, domain.size)")
    for check in MODEL_CHECKS:  # the model's own checks that span sections
        check(cfg)
    if pt.hold_mean_velocity and not (pt.motion == "free" and cfg.fluid.enabled and all(k == "periodic" for f in cfg.bc for k in f)):
        raise ConfigError("particles.hold_mean_velocity = true: needs free spheres in fluid in a box periodic on every axis")
    _check_sieve(cfg)
    _check_region(cfg)
    _check_contact_time(cfg)


def _check_sieve(cfg: Config) -> None:
    pt = cfg.particles
    if pt.top_sieve and not any(hi == "outflow" for _, hi in cfg.bc):
        raise ConfigError("particles.top_sieve = true: needs an outflow face on a high side (x_hi, y_hi or z_hi)")
    if pt.top_sieve and any(lo == "outflow" for lo, _ in cfg.bc):
        raise ConfigError("particles.top_sieve = true: an outflow face on a low side is not supported; put it on the high side")
    if pt.sieve_gap and cfg.fluid.enabled:
        least = sieve_gap(KERNEL_SUPPORT[cfg.ib.kernel], cfg.ib.retraction)
        if pt.sieve_gap < least:
            raise ConfigError(f"particles.sieve_gap = {pt.sieve_gap:g}: must be 0 (the least gap) or >= {least:g} grid "
                              f"spacings (kernel {cfg.ib.kernel}, retraction {cfg.ib.retraction:g}), so that the "
                              "kernel support of a sphere on the sieve stays clear of the outflow face")


def _check_region(cfg: Config) -> None:
    pt = cfg.particles
    lo, hi = cfg.particle_region()
    box = cfg.particle_box()
    for a in range(3):
        if not (0.0 <= lo[a] < hi[a] <= box[a] * (1 + 1e-12)):
            where = "the sieve below the outflow (particles.top_sieve)" if box[a] < cfg.domain.size[a] else "domain.size"
            raise ConfigError(
                f"particles.region = {list(pt.region)}: need 0 <= lo < hi <= {where} on every axis "
                f"(box {[round(b, 9) for b in box]} m; all zeros = whole box)"
            )
    if pt.init in ("lattice", "random", "packed"):
        vol = math.prod(hi[a] - lo[a] for a in range(3))
        phi = pt.count * math.pi * pt.diameter**3 / 6.0 / vol
        if phi > 0.55:
            raise ConfigError(
                f"particles.count = {pt.count}: solid fraction {phi:.2f} of particles.region exceeds 0.55 for init = {pt.init!r}; "
                "enlarge the region (a packed bed comes from init = 'packed', which settles a loose start)"
            )


def _check_contact_time(cfg: Config) -> None:
    pt, col = cfg.particles, cfg.collisions
    if cfg.has_particles and cfg.fluid.enabled and pt.motion == "free":
        # contact duration t_c = contact_substeps dt / substeps; the overlap of a head-on impact at
        # speed v is ~ v t_c / pi: refuse a time step that lets a 1 m/s impact overlap more than 5 % of d
        t_c = col.contact_substeps * cfg.run.dt / col.substeps
        if 1.0 * t_c / math.pi > 0.05 * pt.diameter:
            raise ConfigError(
                f"run.dt = {cfg.run.dt:g}: the contact duration {t_c:.3g} s (collisions.contact_substeps * dt / substeps) "
                f"lets a 1 m/s impact overlap {100 * t_c / math.pi / pt.diameter:.1f} % of the diameter (> 5 %); "
                "raise collisions.substeps or reduce run.dt"
            )


def _check(cfg: Config) -> None:
    """Each section's own values, then what spans sections: the spheres, the devices, the gas's
    boundaries and solvers, and the time step's stability limits."""
    for section in (cfg.domain, cfg.particles, cfg.ib, cfg.collisions):
        section.check()
    _check_particles(cfg)
    if cfg.is_cfd_dem and not cfg.has_particles:
        raise ConfigError("run.model = 'cfd-dem': needs particles (particles.count > 0)")
    for section in (cfg.run, cfg.fluid, cfg.numerics):
        section.check()
    _check_devices(cfg)
    cfg.boundary.check()
    _check_gas(cfg)
    if not cfg.fluid.enabled:
        if not cfg.has_particles:
            raise ConfigError("fluid.enabled = false: a granular-only run needs spheres (particles.count > 0)")
        return  # no fluid: no fluid stability limits
    _check_stability(cfg)


def _check_devices(cfg: Config) -> None:
    r, d = cfg.run, cfg.domain
    total = r.devices * r.processes
    if total > 1:
        what = f"run.devices = {r.devices}" + (f" on run.processes = {r.processes}" if r.processes > 1 else "")
        if cfg.is_cfd_dem or not cfg.fluid.enabled:
            raise ConfigError(f"{what}: only a resolved run with gas (run.model = 'dns', fluid.enabled) "
                              f"splits over devices; the unresolved gas grid and a granular run are too small to split")
        a = "xy".index(r.shard_axis)
        if d.cells[a] < 2 * total:
            raise ConfigError(f"{what}: domain.cells[{a}] = {d.cells[a]} along run.shard_axis = {r.shard_axis!r}; "
                              f"each device needs at least 2 cells (allowed: {d.cells[a] // 2} devices in all)")


def _check_gas(cfg: Config) -> None:
    """The held mean flow, the pressure solver and the initial field against the boundaries."""
    d, f = cfg.domain, cfg.fluid
    if f.hold_mean_velocity:
        for a, axis in enumerate("xyz"):
            if cfg.bc[a][0] != PERIODIC and f.mean_velocity[a] != 0.0:
                raise ConfigError(
                    f"fluid.mean_velocity = {list(f.mean_velocity)}: the {axis} component can be held only along a periodic axis"
                )
        if not any(cfg.bc[a][0] == PERIODIC for a in range(3)):
            raise ConfigError("fluid.hold_mean_velocity = true: needs at least one periodic axis")
    kinds = cfg.boundary.kinds
    if cfg.numerics.poisson == "fft" and any(k != PERIODIC for k in kinds):
        raise ConfigError("numerics.poisson = 'fft': needs periodic boundaries on all faces; use 'dense' or 'auto'")
    if cfg.numerics.poisson == "dct-fft":
        why = dct_fft_applicable(Grid(tuple(d.cells), tuple(d.size), cfg.bc))
        if why:
            raise ConfigError(f"numerics.poisson = 'dct-fft': {why}; use 'dense' or 'auto'")
    if cfg.initial.kind == "taylor-green" and not all(k == PERIODIC for k in kinds[:4]):
        raise ConfigError("initial.kind = 'taylor-green': needs periodic x and y boundaries")
    if cfg.initial.kind == "taylor-green":
        Lx, Ly = d.size[0], d.size[1]
        if not (math.isclose(Lx, 2 * math.pi, rel_tol=1e-9) and math.isclose(Ly, 2 * math.pi, rel_tol=1e-9)):
            raise ConfigError(f"initial.kind = 'taylor-green': domain.size x and y must be 2*pi, got {list(d.size)}")


def _check_stability(cfg: Config) -> None:
    """The advective CFL and explicit viscous limits, from the velocity scale (Config.velocity_scale)."""
    r = cfg.run
    s = cfg.stability()
    limit = min(cfg.numerics.max_cfl, CFL_CEILING)
    if s["cfl"] > limit:
        dt_max = r.dt * limit / s["cfl"]
        raise ConfigError(
            f"run.dt = {r.dt:g}: advective CFL {s['cfl']:.3g} exceeds numerics.max_cfl = {limit:g} "
            f"at velocity scale {s['velocity_scale']:.3g} m/s; allowed run.dt <= {dt_max:.3g} s"
        )
    if cfg.numerics.viscous == "explicit" and s["viscous_number"] > VISCOUS_LIMIT_AB2:
        dt_max = r.dt * VISCOUS_LIMIT_AB2 / s["viscous_number"]
        raise ConfigError(
            f"run.dt = {r.dt:g}: viscous number nu*dt*sum(1/h^2) = {s['viscous_number']:.3g} exceeds "
            f"{VISCOUS_LIMIT_AB2} for numerics.viscous = 'explicit'; allowed run.dt <= {dt_max:.3g} s "
            f"(or numerics.viscous = 'crank-nicolson')"
        )


# Measured boundaries of the stability map (benchmarks/stability.py, docs/results/stability.md "Stability
# map") behind the warnings of :func:`advisories`: settings inside the refused limits above that run
# but lose accuracy.
ACCURATE_CFL = 0.5  # above: the time error of an advected vortex exceeds 2 % over two flow-throughs
# below: drag errors of simple cubic arrays beyond +-10 % even in dilute arrays (solid fraction
# 0.06-0.22), by the number of forcing passes: one pass -12 % at d/4 (within 5 % from d/5); three
# passes +15 ... +28 % at d/4-5, +9 ... +13 % at d/6.5 (within 10 % from d/8)
ACCURATE_D_OVER_DX = {1: 5.0, 2: 8.0}
# collisions, at an impact speed v (the velocity scale): the peak overlap of a contact lasting t_c is
# ~ v t_c / pi; in a dense granular gas (phi = 0.55, e = 1) the energy stays within 1 % while the
# largest overlap stays below ~1 % of d, and is lost fast above (-2 ... -80 %)
ACCURATE_OVERLAP = 0.01
# the impact normal is taken up to one substep h late: oblique (45 deg) impacts err by ~0.45 % of the
# speed per (1 m/s x 1e-5 s) of v h
OBLIQUE_ERROR_PER_VH = 0.45e-2 / 1e-5


class ConfigAdvisory(UserWarning):
    """A setting that runs but sits where the stability map measured a loss of accuracy."""


def advisories(cfg: Config) -> list[str]:
    """Warnings for a config that passes validation but sits where the stability map measured a loss
    of accuracy (each names the setting, the measured effect and what to change). Runs nothing."""
    out = []
    if cfg.fluid.enabled and not cfg.is_cfd_dem and cfg.numerics.max_cfl > ACCURATE_CFL:
        out.append(f"numerics.max_cfl = {cfg.numerics.max_cfl:g}: above {ACCURATE_CFL} the measured time error of an "
                   "advected vortex exceeds 2 % over two flow-throughs at low viscous numbers (measured bounded to "
                   "CFL 1.0-1.1 and unbounded at 1.1-1.2 there; a run stops above 1)")
    # measured with the direct scheme (the carried scheme's retraction is calibrated at each d/h)
    if cfg.has_particles and cfg.fluid.enabled and not cfg.is_cfd_dem and cfg.ib.scheme == "direct":
        ratio = cfg.particles.diameter / cfg.spacing[0]
        passes = cfg.ib.iterations
        least = ACCURATE_D_OVER_DX[min(passes, 2)]
        if ratio < least - 1e-9:
            measured = ("-12 % at solid fraction 0.22, d/4" if passes == 1 else
                        "+15 ... +28 % at solid fraction 0.06-0.22, d/4-5; +9 ... +13 % at d/6.5, with three passes")
            out.append(f"particles.diameter = {cfg.particles.diameter:g} m is {ratio:.3g} grid spacings: below {least:g} "
                       f"with ib.iterations = {passes} the measured drag of simple cubic arrays errs by more than "
                       f"10 % ({measured}); refine domain.cells")
    U = cfg.velocity_scale() if cfg.has_particles and cfg.fluid.enabled else 0.0
    if U > 0:  # collisions, at impacts of the velocity scale
        col, d = cfg.collisions, cfg.particles.diameter
        h = cfg.run.dt / col.substeps
        overlap = U * col.contact_substeps * h / (math.pi * d)
        oblique = OBLIQUE_ERROR_PER_VH * U * h
        if overlap > ACCURATE_OVERLAP:
            out.append(f"collisions.contact_substeps = {col.contact_substeps} with collisions.substeps = {col.substeps}: "
                       f"contacts last {col.contact_substeps * h:.3g} s, so an impact at the velocity scale {U:.3g} m/s "
                       f"overlaps by ~{100 * overlap:.2g} % of d; above {100 * ACCURATE_OVERLAP:g} % a dense granular "
                       "gas loses energy that e = 1 should keep (measured -2 ... -80 %); raise collisions.substeps")
        if oblique > 0.01:
            out.append(f"collisions.substeps = {col.substeps}: substeps of {h:.3g} s at the velocity scale {U:.3g} m/s "
                       f"put oblique impacts ~{100 * oblique:.2g} % off the hard-sphere outcome (measured 0.45 % at "
                       "1 m/s and 1e-5 s); raise collisions.substeps")
    return out


def load_config(source) -> Config:
    """Load a config from a TOML path, a TOML string's parsed dict, or a :class:`Config`."""
    if isinstance(source, Config):
        return source
    if isinstance(source, dict):
        return from_dict(source)
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r}: not found (give the path of a .toml file)")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {str(path)!r}: not a UTF-8 text file") from None
    return from_dict(data)
