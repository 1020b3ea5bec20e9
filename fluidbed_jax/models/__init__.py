"""The models of the gas–solid system, one module each, every one a final subclass of
:class:`AbstractModel`:

=============  ===================  ==================  ================  ======================
name           class                state               params            step
=============  ===================  ==================  ================  ======================
``fluid``      :class:`FluidModel`    ``FluidState``      ``FluidParams``   fluid step
``ib``         :class:`SpheresModel`  ``IBState``         ``IBParams``      fluid + IB (stencils
                                                                          precomputed if fixed)
``bed``        :class:`BedModel`      ``BedState``        ``BedParams``     fluid + IB + Newton–
                                                                          Euler + collisions
``granular``   :class:`GranularModel` ``GranularState``   ``GranularParams``  collisions only
``cfd-dem``    :class:`CFDDEMModel`   ``CFDDEMState``     ``CFDDEMParams``  volume-averaged gas +
                                                                          closure + collisions
=============  ===================  ==================  ================  ======================

A :class:`Scene` holds its model (``scene.model``); the run driver, restart, sensitivities and the
CLI ask it for the step, state, parameters, diagnostics, checkpoint fields and differentiable keys.
:func:`model_for_config` is the one place that decides which model a config runs.
"""

from __future__ import annotations

from .. import config as _config
from .base import AbstractModel as AbstractModel
from .base import Differentiable as Differentiable
from .base import Scene as Scene
from .base import checkpoint_arrays as checkpoint_arrays
from .base import key_path_names as key_path_names
from .base import state_from_checkpoint as state_from_checkpoint
from .base import unmapped_leaves as unmapped_leaves
from .bed import BedModel as BedModel
from .cfd_dem import CFDDEMModel as CFDDEMModel
from .fluid import FluidModel as FluidModel
from .granular import GranularModel as GranularModel
from .granular import GranularParams as GranularParams
from .granular import GranularState as GranularState
from .spheres import SpheresModel as SpheresModel

MODELS: dict[str, AbstractModel] = {m.name: m for m in (FluidModel(), SpheresModel(), BedModel(), GranularModel(), CFDDEMModel())}
_BY_STATE_TYPE = {m.state_type: m for m in MODELS.values()}


def model_for_config(cfg) -> AbstractModel:
    """The model a config runs: CFD-DEM where it has a ``cfd_dem`` section in use, spheres without
    gas granular, free spheres in gas the bed, fixed or prescribed spheres ``ib``, else the gas."""
    if cfg.is_cfd_dem:
        return MODELS["cfd-dem"]
    if not cfg.has_particles:
        return MODELS["fluid"]
    if not cfg.fluid.enabled:
        return MODELS["granular"]
    return MODELS["bed" if cfg.particles.motion == "free" else "ib"]


def _check_config(cfg) -> None:
    model_for_config(cfg).check(cfg)


# load_config runs the config's model's checks that span sections (fluidbed_jax.config.MODEL_CHECKS)
if _check_config not in _config.MODEL_CHECKS:
    _config.MODEL_CHECKS.append(_check_config)


def model_of(scene: Scene) -> AbstractModel:
    """The model that steps a scene."""
    return scene.model


def model_of_state(state) -> AbstractModel:
    model = _BY_STATE_TYPE.get(type(state))
    if model is None:
        raise TypeError(f"{type(state).__name__} is not the state of a registered model ({', '.join(MODELS)})")
    return model


def fluid_of(state):
    """The gas inside any model's state (``FluidState``, CFD-DEM's ``GasState``; ``None`` for granular)."""
    return model_of_state(state).fluid(state)


def particles_of(state):
    """``(pos, vel, omega)`` of the spheres of a state, or ``None``."""
    return model_of_state(state).kinematics(state)


def clock(state):
    """``(time, step)`` of any model's state."""
    return model_of_state(state).clock(state)
