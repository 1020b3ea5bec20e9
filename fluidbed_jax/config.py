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

from .grid import BC_KINDS, FACE_NAMES, INFLOW, OUTFLOW, PERIODIC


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


@dataclasses.dataclass(frozen=True)
class DomainSection:
    size: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cells: tuple[int, int, int] = (16, 16, 16)


@dataclasses.dataclass(frozen=True)
class BoundarySection:
    x_lo: str = PERIODIC
    x_hi: str = PERIODIC
    y_lo: str = PERIODIC
    y_hi: str = PERIODIC
    z_lo: str = PERIODIC
    z_hi: str = PERIODIC
    inflow_velocity: float = 0.0


@dataclasses.dataclass(frozen=True)
class FluidSection:
    density: float = 1.2
    viscosity: float = 1.8e-5
    body_force: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class InitialSection:
    kind: Literal["rest", "uniform", "taylor-green"] = "rest"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: float = 1.0


@dataclasses.dataclass(frozen=True)
class NumericsSection:
    viscous: Literal["explicit", "crank-nicolson"] = "explicit"
    poisson: Literal["auto", "dense", "fft"] = "auto"
    max_cfl: float = 0.5
    velocity_scale: float = 0.0


_SECTIONS = {
    "run": RunSection,
    "domain": DomainSection,
    "boundary": BoundarySection,
    "fluid": FluidSection,
    "initial": InitialSection,
    "numerics": NumericsSection,
}

# Explicit Adams–Bashforth 2 is stable for real negative eigenvalues z = lambda dt in [-1, 0]; the
# 7-point Laplacian's most negative eigenvalue is -4 sum(1/h^2), hence nu dt sum(1/h^2) <= 1/4.
VISCOUS_LIMIT_AB2 = 0.25
# Hard limit of the advective CFL number dt sum(|u_a|/h_a) accepted at all (AB2 + central differences
# need well below 1; the default max_cfl is 0.5).
CFL_CEILING = 1.0


@dataclasses.dataclass(frozen=True)
class Config:
    run: RunSection = RunSection()
    domain: DomainSection = DomainSection()
    boundary: BoundarySection = BoundarySection()
    fluid: FluidSection = FluidSection()
    initial: InitialSection = InitialSection()
    numerics: NumericsSection = NumericsSection()

    def to_dict(self) -> dict:
        out = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
        return out

    def replace(self, overrides: dict) -> "Config":
        """A new, re-validated config with dotted-key overrides, e.g. ``{"fluid.viscosity": 2e-5}``."""
        d = self.to_dict()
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
        return max(abs(self.boundary.inflow_velocity), u_init, u_force)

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
    return {int: "an integer", float: "a number", str: "a string"}[tp]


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
    _check(cfg)
    return cfg


def _check(cfg: Config) -> None:
    r, d, b, f = cfg.run, cfg.domain, cfg.boundary, cfg.fluid
    for key, val in (
        ("run.steps", r.steps),
        ("run.dt", r.dt),
        ("run.chunk", r.chunk),
        ("domain.size", d.size),
        ("domain.cells", d.cells),
        ("fluid.density", f.density),
        ("fluid.viscosity", f.viscosity),
        ("numerics.max_cfl", cfg.numerics.max_cfl),
    ):
        _positive(key, val)
    if r.snapshot_every < 0:
        raise ConfigError(f"run.snapshot_every = {r.snapshot_every}: must be >= 0 (0 = no field snapshots)")
    if min(d.cells) < 2:
        raise ConfigError(f"domain.cells = {list(d.cells)}: need at least 2 cells along every axis")
    if cfg.numerics.velocity_scale < 0:
        raise ConfigError(f"numerics.velocity_scale = {cfg.numerics.velocity_scale}: must be >= 0 (0 = estimate)")
    for face in FACE_NAMES:
        kind = getattr(b, face)
        if kind not in BC_KINDS:
            raise ConfigError(f"boundary.{face} = {kind!r}: must be one of {', '.join(BC_KINDS)}")
    for axis, (lo, hi) in zip("xyz", cfg.bc):
        if (lo == PERIODIC) != (hi == PERIODIC):
            raise ConfigError(
                f"boundary.{axis}_lo = {lo!r}, boundary.{axis}_hi = {hi!r}: periodic must be set on both faces of an axis or on neither"
            )
    kinds = [k for pair in cfg.bc for k in pair]
    if INFLOW in kinds and OUTFLOW not in kinds:
        raise ConfigError("boundary: an 'inflow' face needs an 'outflow' face (mass entering the box must leave it)")
    if INFLOW in kinds and b.inflow_velocity <= 0:
        raise ConfigError(f"boundary.inflow_velocity = {b.inflow_velocity}: must be > 0 with an 'inflow' face")
    if INFLOW not in kinds and b.inflow_velocity != 0:
        raise ConfigError(f"boundary.inflow_velocity = {b.inflow_velocity}: set but no face is 'inflow'")
    if cfg.numerics.poisson == "fft" and any(k != PERIODIC for k in kinds):
        raise ConfigError("numerics.poisson = 'fft': needs periodic boundaries on all faces; use 'dense' or 'auto'")
    if cfg.initial.kind == "taylor-green" and not all(k == PERIODIC for k in kinds[:4]):
        raise ConfigError("initial.kind = 'taylor-green': needs periodic x and y boundaries")
    if cfg.initial.kind == "taylor-green":
        Lx, Ly = d.size[0], d.size[1]
        if not (math.isclose(Lx, 2 * math.pi, rel_tol=1e-9) and math.isclose(Ly, 2 * math.pi, rel_tol=1e-9)):
            raise ConfigError(f"initial.kind = 'taylor-green': domain.size x and y must be 2*pi, got {list(d.size)}")
    if r.output and not r.output.endswith((".h5", ".nc")):
        raise ConfigError(f"run.output = {r.output!r}: must end with .h5 or .nc")
    # Stability limits, computed from the velocity scale (see Config.velocity_scale).
    s = cfg.stability()
    limit = min(cfg.numerics.max_cfl, CFL_CEILING)
    if cfg.numerics.max_cfl > CFL_CEILING:
        raise ConfigError(f"numerics.max_cfl = {cfg.numerics.max_cfl}: must be <= {CFL_CEILING}")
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
