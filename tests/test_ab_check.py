"""The A/B check of a refactor (benchmarks/ab_scene_step.py): every field of the two final states is
matched (through the checkpoint name map for model states, by key path for plain pytrees) and
bitwise equal, or the check fails and names the field."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from ab_scene_step import compare_states, named_fields  # noqa: E402


def _state(**over):
    s = {"fluid": {"vel": np.arange(6.0, dtype=np.float32), "p": np.ones(3, np.float32)}, "step": np.int32(4)}
    for k, v in over.items():
        s["fluid"][k] = v
    return s


def test_equal_states_pass():
    r = compare_states(_state(), _state(), {})
    assert r["ok"] and r["compared"] == 3


def test_a_field_without_partner_fails_and_is_named():
    r = compare_states(_state(extra=np.zeros(2)), _state(), {})
    assert not r["ok"] and r["unmatched"] == ["fluid_extra"]


def test_a_renamed_field_is_matched_through_the_map():
    old = {"fluid": {"velocity": np.arange(6.0, dtype=np.float32), "p": np.ones(3, np.float32)}, "step": np.int32(4)}
    assert not compare_states(_state(), old, {})["ok"]
    assert compare_states(_state(), old, {"fluid_velocity": "fluid_vel"})["ok"]


def test_one_ulp_or_a_dtype_change_fails():
    v = np.arange(6.0, dtype=np.float32)
    v[3] = np.nextafter(v[3], np.float32(10))
    r = compare_states(_state(vel=v), _state(), {})
    assert not r["ok"] and r["not_bitwise_equal"] == ["fluid_vel"] and 0 < r["max_state_difference"] < 1e-6
    r = compare_states(_state(p=np.ones(3, np.float64)), _state(), {})
    assert not r["ok"] and len(r["mismatched"]) == 1


def test_two_old_fields_renamed_onto_one_fail():
    """A field dropped at the new revision cannot hide behind a rename onto a field that stayed."""
    old = {"a": np.zeros(2), "b": np.zeros(2)}
    r = compare_states({"b": np.zeros(2)}, old, {"a": "b"})
    assert not r["ok"] and "b" in r["unmatched"]
    with pytest.raises(ValueError, match="not field names"):
        compare_states({"b": np.zeros(2)}, old, {"c": "b"})


def _ib_state():
    from fluidbed_jax.config import load_config
    from fluidbed_jax.scene import initial_state, scene_from_config

    cfg = load_config("configs/fixed_array.toml").replace({"domain.cells": [16, 16, 16], "particles.count": 2})
    return initial_state(cfg, scene_from_config(cfg))


def test_a_model_state_is_named_by_the_checkpoint_map_and_an_old_one_translated():
    """A revision with the map names the fields by it; one before it by key path, which today's map
    translates: the same state gets the same names both ways, the fixed spheres' stencils (derived,
    outside the map) by key path."""
    st = _ib_state()
    new, old = named_fields(st), named_fields(st, "no_such_package")
    assert set(new) == set(old) and {"u", "sphere_position", "marker_force", "derived:stencils_0_corner"} <= set(new)
    assert compare_states(st, st, {}, "no_such_package")["ok"]
    moved = type(st)(**{**{f: getattr(st, f) for f in ("fluid", "spheres", "torque", "marker_force", "stencils")},
                        "force": st.force + 1.0})
    r = compare_states(moved, st, {}, "no_such_package")
    assert not r["ok"] and r["not_bitwise_equal"] == ["force"]
