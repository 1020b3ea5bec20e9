"""Bad input gets one clear message naming the key and what is allowed, exit status 2, no traceback."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluidbed_jax.cli import main
from fluidbed_jax.config import ConfigError, Config, from_dict, load_config

ROOT = Path(__file__).resolve().parents[1]

GOOD = {
    "run": {"steps": 10, "dt": 1e-5},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [8, 6, 16]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
}


def _with(section, key, value):
    d = {k: dict(v) for k, v in GOOD.items()}
    d.setdefault(section, {})[key] = value
    return d


def _p(**sections):
    """GOOD with 5 spheres on a grid fine enough for them (d/h = 6), plus ``sections`` overrides."""
    d = {k: dict(v) for k, v in GOOD.items()}
    d["domain"] = {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]}
    d["particles"] = {"count": 5}
    for sec, vals in sections.items():
        d.setdefault(sec, {}).update(vals)
    return d


BAD = [
    # (config dict, words the message must contain)
    (_with("run", "stepz", 10), ["run.stepz", "unknown key", "steps"]),
    ({**GOOD, "fluids": {}}, ["[fluids]", "allowed sections"]),
    (_with("run", "steps", "ten"), ["run.steps", "'ten'", "integer"]),
    (_with("run", "steps", 0), ["run.steps", "> 0"]),
    (_with("run", "dt", -1e-5), ["run.dt", "> 0"]),
    (_with("fluid", "viscosity", 0.0), ["fluid.viscosity", "> 0"]),
    (_with("fluid", "density", -1.2), ["fluid.density", "> 0"]),
    (_with("domain", "size", [0.004, 0.0, 0.008]), ["domain.size", "> 0"]),
    (_with("domain", "cells", [8, 6]), ["domain.cells", "list of 3"]),
    (_with("domain", "cells", [8, 6.5, 16]), ["domain.cells[1]", "integer"]),
    (_with("boundary", "x_lo", "slip"), ["boundary.x_lo", "'slip'", "periodic, wall, inflow, outflow"]),
    (_with("boundary", "x_lo", "periodic"), ["boundary.x_lo", "periodic", "both faces"]),
    (_with("boundary", "z_hi", "wall"), ["inflow", "outflow"]),
    (_with("boundary", "inflow_velocity", 0.0), ["boundary.inflow_velocity", "> 0"]),
    (_with("run", "dt", 1e-3), ["run.dt", "CFL", "allowed run.dt <="]),
    (_with("fluid", "viscosity", 3e-3), ["run.dt", "viscous number", "crank-nicolson"]),
    (_with("run", "precision", "float16"), ["run.precision", "'float32'", "'float64'"]),
    (_with("numerics", "viscous", "implicit"), ["numerics.viscous", "'explicit'"]),
    (_with("numerics", "poisson", "fft"), ["numerics.poisson", "periodic"]),
    (_with("domain", "cells", [8, 6, 15]) | {"numerics": {"poisson": "dct-fft"}}, ["numerics.poisson", "15 cells along z", "even"]),
    ({**GOOD, "boundary": {**GOOD["boundary"], "z_lo": "outflow", "inflow_velocity": 0.0}, "numerics": {"poisson": "dct-fft"}},
     ["numerics.poisson", "outflow face at one end of z", "'dense'"]),
    (_with("run", "output", "out.txt"), ["run.output", ".h5"]),
    (_with("initial", "kind", "taylor-green"), ["taylor-green", "periodic"]),
    (_with("fluid", "body_force", [0, 0, float("nan")]), ["fluid.body_force[2]", "finite"]),
    (_with("fluid", "enabled", "yes"), ["fluid.enabled", "true or false"]),
    (_with("fluid", "mean_velocity", [0.1, 0, 0]), ["fluid.mean_velocity", "hold_mean_velocity"]),
    (_p(particles={"count": -3}), ["particles.count", ">= 0"]),
    (_p(particles={"diameter": 4e-4}), ["particles.diameter", "grid spacings", ">= 4"]),
    (_p(particles={"restitution": 1.5}), ["particles.restitution", "(0, 1]"]),
    (_p(particles={"motion": "wobble"}), ["particles.motion", "'free'"]),
    (_p(particles={"init": "file"}), ["particles.positions_file"]),
    (_p(particles={"init": "file", "positions_file": "nowhere.npy"}), ["particles.positions_file", "not found"]),
    (_p(particles={"density": 1.0}), ["particles.density", ">= 1.02"]),
    (_p(particles={"count": 500}), ["particles.count", "solid fraction", "0.55"]),
    (_p(particles={"region": [0, 0, 0, 0.004, 0.003, 0.009]}), ["particles.region", "domain.size"]),
    (_p(particles={"expand": 0.5}), ["particles.expand", "[1, 4]"]),
    (_p(particles={"packing_restitution": 0.0}), ["particles.packing_restitution", "(0, 1]"]),
    (_p(particles={"packing_friction": -0.1}), ["particles.packing_friction", ">= 0"]),
    (_p(particles={"hold_mean_velocity": True}), ["particles.hold_mean_velocity", "periodic on every axis"]),
    (_p(particles={"top_sieve": True, "region": [0, 0, 0, 0.004, 0.003, 0.008]}), ["particles.region", "sieve"]),
    (_p(particles={"top_sieve": True}, boundary={"z_lo": "periodic", "z_hi": "periodic"}), ["particles.top_sieve", "outflow face"]),
    (_p(particles={"sieve_gap": 4.0}), ["particles.sieve_gap", "particles.top_sieve = true"]),
    (_p(particles={"top_sieve": True, "sieve_gap": 1.5}), ["particles.sieve_gap", ">= 2", "outflow face"]),
    (_p(ib={"kernel": "gauss"}), ["ib.kernel", "'roma3'"]),
    (_p(ib={"iterations": 0}), ["ib.iterations", "[1, 20]"]),
    (_p(collisions={"substeps": 1, "contact_substeps": 20}), ["run.dt", "contact duration", "collisions.substeps"]),
    (_p(domain={"size": [0.004, 0.003, 0.008], "cells": [24, 20, 48]}), ["domain", "equal spacing"]),
]


@pytest.mark.parametrize("data,words", BAD, ids=[w[0] for _, w in BAD])
def test_bad_config_message_and_exit_2(tmp_path, capsys, data, words):
    with pytest.raises(ConfigError) as exc:
        from_dict(data)
    for w in words:
        assert w in str(exc.value)
    # Through the CLI: exit 2, one line on stderr, nothing written.
    cfg = tmp_path / "c.toml"
    cfg.write_text(_toml(data))
    out = tmp_path / "o.h5"
    assert main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert not out.exists()


def test_expanded_bed_must_fit(tmp_path, capsys):
    """particles.expand stretches the bed about its bottom layer; a bed stretched above the box is
    refused by the run (exit 2, one line naming the largest allowed factor), nothing written."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(_toml(_p(particles={"count": 20, "expand": 3.9})))
    out = tmp_path / "o.h5"
    assert main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "particles.expand = 3.9" in err[0] and "allowed expand <=" in err[0]
    assert not out.exists()


def _toml(d):
    def val(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, float) and v != v:
            return "nan"
        return repr(v)

    lines = []
    for sec, kv in d.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {val(v)}" for k, v in kv.items()]
    return "\n".join(lines) + "\n"


@settings(max_examples=40, deadline=None)
@given(
    key=st.sampled_from([("run", "dt"), ("fluid", "viscosity"), ("fluid", "density"), ("run", "steps"), ("run", "chunk")]),
    value=st.one_of(st.integers(max_value=0), st.floats(max_value=0.0, allow_nan=False)),
)
def test_non_positive_values_refused(key, value):
    sec, k = key
    if k in ("steps", "chunk") and isinstance(value, float):
        value = int(value) if value > -1e18 else -1
    with pytest.raises(ConfigError, match=rf"{sec}\.{k}"):
        from_dict(_with(sec, k, value))


def test_cli_entry_point_no_traceback(tmp_path):
    """``python -m fluidbed_jax.cli`` turns a config error and a case's value error into exit status 2
    and one line (the other refusals go through ``main`` in-process: test_bad_input.py)."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nsteps = = 3\n")
    for args in (["run", str(bad)], ["validate", "duct", "--aspect", "0.5"]):
        p = subprocess.run([sys.executable, "-m", "fluidbed_jax.cli", *args], capture_output=True, text=True, cwd=tmp_path)
        assert p.returncode == 2, (args, p.stderr)
        assert "Traceback" not in p.stderr and p.stderr.startswith("error:"), p.stderr
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_reference_config_documents_every_key():
    text = (ROOT / "configs" / "reference.toml").read_text()
    data = tomllib.loads(text)
    defaults = Config().to_dict()
    for sec, keys in defaults.items():
        assert set(data[sec]) == set(keys), sec
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith("#"):
            assert "#" in line, f"undocumented: {line}"


def test_replace_dotted_keys_revalidates():
    cfg = from_dict(GOOD)
    c2 = cfg.replace({"fluid.viscosity": 3.6e-5, "run.name": "b"})
    assert c2.fluid.viscosity == 3.6e-5 and c2.run.name == "b" and cfg.fluid.viscosity == 1.8e-5
    with pytest.raises(ConfigError, match="fluid.viscosity"):
        cfg.replace({"fluid.viscosity": -1.0})
    with pytest.raises(ConfigError, match="section.key"):
        cfg.replace({"viscosity": 1.0})


@pytest.mark.parametrize("path", sorted(str(p) for p in (Path(__file__).parent.parent / "configs").glob("*.toml")))
def test_shipped_configs_load_and_plan(path, capsys, monkeypatch):
    """Every config in configs/ passes validation and plans (cells, CFL, memory) through the CLI,
    with the stated time step inside the configured CFL limit; a packing kept in configs/ was
    settled by the protocol of each config that names it, so the run reads it instead of settling anew."""
    from fluidbed_jax.cli import main

    monkeypatch.chdir(Path(__file__).parent.parent)  # the configs' relative paths
    cfg = load_config(path)
    assert main(["plan", path, "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    if cfg.particles.init == "packed" and cfg.particles.positions_file.startswith("configs/"):
        assert plan["initial_packing"].startswith(f"read from {cfg.particles.positions_file}")
    raw = tomllib.loads(Path(path).read_text())
    u0 = raw.get("boundary", {}).get("inflow_velocity", 0.0)
    if u0 > 0 and raw.get("particles", {}).get("count", 0) > 0 and "velocity_scale" not in raw.get("numerics", {}):
        # a bed: the gas through its pores at 2.5 U0, all three components, on the file's own grid
        dom = raw["domain"]
        want = raw["run"]["dt"] * 2.5 * u0 * sum(n / L for n, L in zip(dom["cells"], dom["size"]))
        assert plan["velocity_scale_m_s"] == pytest.approx(2.5 * u0, rel=1e-12)
        assert plan["cfl"] == pytest.approx(want, rel=1e-9)
    assert plan["warnings"] == []  # the shipped configs sit inside the stability map's accurate region


def test_advisories_name_the_setting_outside_the_accurate_region(tmp_path, capsys):
    """Settings that pass validation but lie where the stability map measured a loss of accuracy
    are warned about (plan and run), with the key and the measured effect; inside, nothing."""
    from fluidbed_jax.config import advisories

    one_pass = {"ib": {"iterations": 1, "scheme": "direct"}}
    assert advisories(load_config(_p(**one_pass))) == []  # d/6, one pass: within 5 % down to d/5 (dilute)
    assert advisories(load_config(_p())) == []  # the carried scheme's retraction is calibrated at d/6
    (msg,) = advisories(load_config(_p(ib={"scheme": "direct"})))  # d/6, direct, three passes: +9 ... +13 % at d/6.5
    assert "particles.diameter" in msg and "ib.iterations = 3" in msg and "below 8" in msg
    coarse = _p(**one_pass) | {"domain": {"size": [0.004, 0.004 * 14 / 18, 0.008], "cells": [18, 14, 36]}}  # d/4.5
    (msg,) = advisories(load_config(coarse))
    assert "4.5 grid spacings" in msg and "below 5" in msg
    (msg,) = advisories(load_config(_p(**one_pass, collisions={"substeps": 5, "contact_substeps": 40})))
    assert msg.startswith("collisions.contact_substeps = 40") and "~3.2 % of d" in msg  # 1.25 m/s x 8e-5 s / pi
    (msg,) = advisories(load_config(_with("numerics", "max_cfl", 0.8)))
    assert msg.startswith("numerics.max_cfl = 0.8") and "unbounded at 1.1-1.2" in msg
    cfg = tmp_path / "c.toml"
    cfg.write_text(_toml(_with("numerics", "max_cfl", 0.8)))
    assert main(["plan", str(cfg), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == [msg]


def test_sieve_gap_sets_the_sieve_height():
    """The spheres' box ends particles.sieve_gap grid spacings below the outflow (2 by default)."""
    base = _p(particles={"top_sieve": True})
    h = from_dict(base).spacing[2]
    top = from_dict(base).domain.size[2]
    assert from_dict(base).particle_box()[2] == pytest.approx(top - 2 * h, rel=1e-12)
    moved = from_dict(_p(particles={"top_sieve": True, "sieve_gap": 6.5}))
    assert moved.particle_box()[2] == pytest.approx(top - 6.5 * h, rel=1e-12)


def test_calibrated_retraction_follows_a_changed_resolution():
    """A config without ``ib.retraction`` gets the value calibrated at its d/h; ``replace`` with new
    ``domain.cells`` calibrates again at the new d/h (d/13: between the table's rows at d/9.89 and d/13.89), while a
    given value stays as given through later overrides."""
    from fluidbed_jax.ib.retraction import calibrated_retraction

    cfg = load_config("configs/paper_bed_d6.5.toml")  # 96 x 36 x 272 cells of d/6.5
    assert cfg.ib.retraction == pytest.approx(calibrated_retraction(6.5, "roma3"))
    fine = cfg.replace({"domain.cells": [192, 72, 544]})  # d/13
    assert fine.ib.retraction == pytest.approx(0.420 + (13.0 - 9.89) / (13.89 - 9.89) * (0.379 - 0.420))
    pinned = cfg.replace({"domain.cells": [192, 72, 544], "ib.retraction": 0.3}).replace({"run.steps": 5})
    assert pinned.ib.retraction == 0.3
