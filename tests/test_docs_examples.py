"""The Python examples of docs/python_api.md stay true to the package: every module, name and keyword
argument they use exists, and the in-memory and models examples run on a small bed."""

import ast
import importlib
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

import fluidbed_jax as fb

DOC = Path(__file__).resolve().parent.parent / "docs" / "python_api.md"


def _blocks():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def _resolve(dotted: str):
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for p in parts[i:]:
            obj = getattr(obj, p)
        return obj
    raise ModuleNotFoundError(dotted)


def _names(tree, aliases):
    """``(dotted name, keyword names)`` of each call on an imported name, and each imported name."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out += [(f"{node.module}.{a.name}", ()) for a in node.names]
        elif isinstance(node, ast.Call):
            f = ast.unparse(node.func)
            head = f.split(".")[0]
            if head in aliases:
                out.append((aliases[head] + f[len(head):], tuple(k.arg for k in node.keywords if k.arg)))
    return out


def test_every_name_the_examples_use_exists():
    """Each ``from M import N``, and each call on an imported name (``fb.run(...)``, ``models.model_for_config``)
    with its keyword arguments, resolves in the installed package: a renamed function, module or
    keyword in the code fails here until the document follows."""
    checked = 0
    for src in _blocks():
        tree = ast.parse(src)
        aliases = {"fb": "fluidbed_jax"}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module.startswith("fluidbed_jax"):
                aliases.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names})
            elif isinstance(node, ast.Import):
                aliases.update({a.asname or a.name: a.name for a in node.names if a.name.startswith("fluidbed_jax")})
        for dotted, kwargs in _names(tree, aliases):
            if not dotted.startswith("fluidbed_jax"):
                continue
            obj = _resolve(dotted)
            checked += 1
            if kwargs and callable(obj):
                params = inspect.signature(obj).parameters
                if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
                    assert set(kwargs) <= set(params), (dotted, set(kwargs) - set(params))
    assert checked >= 20


def test_the_in_memory_and_models_examples_run():
    """The in-memory block on the duct (a step that compiles in seconds), and the models block on the
    demo bed reduced to 6 spheres on a lattice (without stepping it)."""
    from fluidbed_jax import models
    from fluidbed_jax.scene import initial_positions

    cfg = fb.load_config("configs/duct.toml")
    scene = fb.scene_from_config(cfg)
    state = fb.initial_state(cfg, scene)
    params = fb.params_from_config(cfg, scene)
    step = fb.make_step(scene)
    state = fb.advance(scene, state, params, steps=2)
    assert int(fb.simulate.clock(state)[1]) == 2 and step is not None

    cfg = fb.load_config("configs/demo.toml").replace({"particles.init": "lattice", "particles.count": 6})
    positions = initial_positions(cfg)
    model = models.model_for_config(cfg)
    assert type(model).__name__ == "BedModel"  # as the document says
    scene = model.from_config(cfg, positions)
    state = model.init(cfg, scene, positions)
    h = float(model.diagnostics(state, model.params(cfg, scene), scene)["bed_height_mean"])
    assert h == pytest.approx(2 * np.mean(positions[:, 2]), rel=1e-6)
    assert "particles.density" in sorted(model.differentiable)
    np.testing.assert_array_equal(np.asarray(models.checkpoint_arrays(model, state)["sphere_position"]),
                                  np.asarray(positions, np.float32))
    ps = state.particles  # the particle-state block
    assert ps.pos.shape == (6, 3) and ps.neighbours.capacity == scene.particles.max_neighbours
    assert ps.wall_history.age.shape == (6, len(scene.particles.walls))
    still = ps.with_kinematics(vel=0.0 * ps.vel + 1.0)
    assert float(still.vel[0, 0]) == 1.0 and still.pos is ps.pos
