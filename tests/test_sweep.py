"""Batch sweeps: the product of values, grouped by compiled scene; each member equals its config run
alone; one output readable with open_run; bad --set refused by name."""

import json

import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax.cli import main
from fluidbed_jax.sweep import members_of, sweep

L = 2 * np.pi
TG = {
    "run": {"name": "sw", "steps": 20, "dt": 0.02, "chunk": 10, "precision": "float64"},
    "domain": {"size": [L, L, L / 8], "cells": [16, 16, 2]},
    "fluid": {"density": 1.0, "viscosity": 0.1},
    "initial": {"kind": "taylor-green", "amplitude": 1.0},
}


def test_members_are_the_product_last_key_fastest():
    assert members_of({"a.x": [1, 2], "b.y": ["p", "q"]}) == [
        {"a.x": 1, "b.y": "p"}, {"a.x": 1, "b.y": "q"}, {"a.x": 2, "b.y": "p"}, {"a.x": 2, "b.y": "q"}]


def test_sweep_members_equal_separate_runs(tmp_path, capsys, monkeypatch):
    """2 viscosities (vmapped members) x 2 viscous schemes (a static choice: two compiled groups):
    each group is compiled once for its two chunks and two members (counted at the vmapped chunk's
    lowering); each member's kinetic energy equals the same config run alone (vmapped and single
    compiled code may differ in the last bit, hence 1e-12); the output opens with open_run."""
    from fluidbed_jax import ensemble

    lowerings = []
    chunk_of = ensemble.ensemble_chunk

    class Counted:
        def __init__(self, scene, n):
            self.f = chunk_of(scene, n)

        def lower(self, *args):
            lowerings.append(1)
            return self.f.lower(*args)

        def __call__(self, *args):  # a call of the jitted function would compile it again
            raise AssertionError("the vmapped chunk is called without its compiled form")

    monkeypatch.setattr(ensemble, "ensemble_chunk", Counted)
    cfg = fb.load_config(TG)
    path = tmp_path / "tg.toml"
    path.write_text("\n".join(f"[{s}]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in kv.items()) for s, kv in TG.items()) + "\n")
    out = tmp_path / "s.h5"
    code = main(["sweep", str(path), "--set", "fluid.viscosity=0.1,0.2", "--set", "numerics.viscous=explicit,crank-nicolson",
                 "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["compiled_groups"] == 2 and len(summary["members"]) == 4
    assert len(lowerings) == 2  # once per group, not per chunk or member
    monkeypatch.undo()
    with fb.open_run(out) as ds:
        assert ds["kinetic_energy"].dims == ("member", "time") and ds.sizes["member"] == 4
        nus, schemes = ds["fluid.viscosity"].values, ds["numerics.viscous"].values
        ke = ds["kinetic_energy"].values
        np.testing.assert_array_equal(ds["step"], [10, 20])
    for i in range(4):
        alone = fb.run(cfg.replace({"fluid.viscosity": float(nus[i]), "numerics.viscous": str(schemes[i])}), tmp_path / f"m{i}.h5")
        with fb.open_run(alone["path"]) as r:
            np.testing.assert_allclose(ke[i], r["kinetic_energy"].values[1:], rtol=1e-12)
    assert ke[0, -1] > ke[2, -1]  # more viscous, more decay


@pytest.mark.parametrize("args,words", [
    (["--set", "fluid.viscosity"], ["KEY=V1,V2"]),
    (["--set", "fluid.nope=1,2"], ["unknown config key"]),
    (["--set", "fluid.viscosity=a,b"], ["'a'", "float"]),
    (["--set", "fluid.viscosity=-1,0.1"], ["fluid.viscosity"]),
    (["--set", "domain.cells=8,8"], ["list-valued"]),
])
def test_bad_sweep_arguments(tmp_path, capsys, args, words):
    path = tmp_path / "tg.toml"
    path.write_text("\n".join(f"[{s}]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in kv.items()) for s, kv in TG.items()) + "\n")
    assert main(["sweep", str(path), *args, "--out", str(tmp_path / "o.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and all(w in err[0] for w in words), err
    assert not (tmp_path / "o.h5").exists()
