"""The models package: one model per kind of simulation, each with a complete checkpoint name map,
old checkpoint names translated exactly, and no code outside it that infers a scene's kind."""

import ast
import dataclasses
from pathlib import Path

import jax
import numpy as np
import pytest

from fluidbed_jax import models
from fluidbed_jax.config import load_config
from fluidbed_jax.recorder import state_arrays
from fluidbed_jax.scene import initial_state, scene_from_config

PACKAGE = Path(__file__).resolve().parent.parent / "fluidbed_jax"

SMALL = {
    "fluid": ("configs/duct.toml", {}),
    "ib": ("configs/fixed_array.toml", {"domain.cells": [16, 16, 16], "particles.count": 2}),
    "bed": ("configs/demo.toml", {"particles.init": "lattice", "particles.count": 6}),
    "granular": ("configs/demo.toml", {"particles.init": "lattice", "particles.count": 6, "fluid.enabled": False}),
    "cfd-dem": ("configs/cpu_bed_cfddem.toml", {"particles.count": 20}),
}


@pytest.fixture(scope="module")
def states():
    out = {}
    for name, (path, changes) in SMALL.items():
        cfg = load_config(path).replace(changes)
        scene = scene_from_config(cfg)
        out[name] = (scene, initial_state(cfg, scene))
    return out


def test_each_config_runs_its_model(states):
    for name, (scene, state) in states.items():
        assert scene.model is models.MODELS[name] and scene.kind == name
        assert isinstance(state, scene.model.state_type) and models.model_of_state(state) is scene.model
        assert scene.model.has_spheres == (scene.model.kinematics(state) is not None), name


def test_the_checkpoint_map_holds_every_leaf_once(states):
    """Every state leaf is stored under exactly one stable name or derived; a model whose map lost a
    field, or named one twice, is caught with the field's key path."""
    for name, (scene, state) in states.items():
        assert models.unmapped_leaves(scene.model, state) == [], name
    scene, state = states["bed"]
    fields = dict(scene.model.checkpoint_fields)
    lost = fields.pop("contact_spring")
    short = type("Short", (), {"checkpoint_fields": fields, "derived_fields": ()})()
    missing = models.unmapped_leaves(short, state)
    assert len(missing) == 1 and missing[0].endswith("spring") and "wall" not in missing[0]
    twice = type("Twice", (), {"checkpoint_fields": {**scene.model.checkpoint_fields, "again": lost}, "derived_fields": ()})()
    assert len(models.unmapped_leaves(twice, state)) == 1


def test_old_key_path_names_translate_to_the_same_leaves(states):
    """A format <= 3 file named its fields by key path: each old name the map derives is the key
    path of the very leaf its stable name stores (so an old file's arrays land where they belong).
    The collision resolver's state was flat then: today's ``kinematics.pos`` was ``pos``, and so on
    (``LEGACY_ATTRIBUTES``; the committed format-3 files in test_run restart through it)."""
    from fluidbed_jax.particles.state import LEGACY_ATTRIBUTES

    def old_path(path):
        keys = [str(getattr(k, "name", getattr(k, "idx", k))) for k in path]
        for i in range(len(keys) - 1):
            if (keys[i], keys[i + 1]) in LEGACY_ATTRIBUTES:
                keys[i : i + 2] = [LEGACY_ATTRIBUTES[keys[i], keys[i + 1]]]
                break
        return "_".join(keys)

    for name, (scene, state) in states.items():
        by_path = {old_path(p): leaf for p, leaf in jax.tree_util.tree_flatten_with_path(state)[0]}
        stored = state_arrays(state)
        legacy = models.key_path_names(scene.model)
        assert set(legacy.values()) == set(stored), name
        for old, new in legacy.items():
            assert by_path[old] is stored[new], (name, old, new)


def test_a_state_round_trips_through_its_checkpoint(states):
    """Stored fields come back in place, with their dtypes; a missing field or a wrong shape is
    refused by name."""
    scene, state = states["bed"]
    model = scene.model
    arrays = {k: np.asarray(v) + (1 if np.issubdtype(np.asarray(v).dtype, np.floating) else 0)
              for k, v in state_arrays(state).items()}
    back = models.state_from_checkpoint(model, arrays, state)
    got = state_arrays(back)
    for k, v in arrays.items():
        assert got[k].dtype == state_arrays(state)[k].dtype
        np.testing.assert_array_equal(np.asarray(got[k]), v.astype(got[k].dtype), err_msg=k)
    with pytest.raises(ValueError, match="'contact_spring'"):
        models.state_from_checkpoint(model, {k: v for k, v in arrays.items() if k != "contact_spring"}, state)
    assert models.state_from_checkpoint(model, {k: v for k, v in arrays.items() if k != "max_overlap"}, state,
                                        added=("max_overlap",)) is not None
    with pytest.raises(ValueError, match="'u' has shape"):
        models.state_from_checkpoint(model, {**arrays, "u": arrays["u"][:-1]}, state)


def test_differentiable_keys_are_leaves_of_the_params(states):
    """Each model's differentiable keys name leaves of its own parameter pytree."""
    for name, (path, changes) in SMALL.items():
        cfg = load_config(path).replace(changes)
        scene = states[name][0]
        params = scene.model.params(cfg, scene)
        leaves = {id(x) for x in jax.tree_util.tree_leaves(params)}
        for key, d in scene.model.differentiable.items():
            got = d.leaves(params)
            assert got and all(x is None or id(x) in leaves for x in got), (name, key)


def _outside_models():
    for path in sorted(PACKAGE.rglob("*.py")):
        if "models" not in path.relative_to(PACKAGE).parts:
            yield path


# state and params attributes that tell the models apart
PARTS = ("particles", "fluid", "gas", "spheres", "force", "torque", "radius", "stencils", "drag", "marker_force")


def test_no_module_outside_models_infers_a_scene_kind():
    """Outside ``models/``, no ``isinstance`` on a model's state or params class, no ``hasattr`` or
    ``getattr`` probing for a part that only some models have, and no comparison of a scene's
    ``.kind`` or a model's ``.name``: they ask the scene's model."""
    # FluidState is also the gas part of the IB and bed states: the sharding finds it inside any state
    names = {m.state_type.__name__ for m in models.MODELS.values()} - {"FluidState"} | {
        "IBParams", "BedParams", "GranularParams", "CFDDEMParams"}
    found = []
    for path in _outside_models():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                args = ast.unparse(node)
                if node.func.id == "isinstance" and any(n in args for n in names):
                    found.append(f"{path.name}:{node.lineno}: {args}")
                if node.func.id in ("hasattr", "getattr") and len(node.args) > 1 and isinstance(node.args[1], ast.Constant) \
                        and node.args[1].value in PARTS:
                    found.append(f"{path.name}:{node.lineno}: {args}")
            if isinstance(node, ast.Compare) and isinstance(node.left, ast.Attribute) and (
                    (node.left.attr == "kind" and "scene" in ast.unparse(node.left))
                    or (node.left.attr == "name" and "model" in ast.unparse(node.left))):
                found.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    assert found == [], found


def test_models_are_final_and_hold_no_fields():
    for m in models.MODELS.values():
        assert dataclasses.fields(m) == () and hash(m) == hash(type(m)()) and m == type(m)()
        assert getattr(type(m), "__final__", False)
