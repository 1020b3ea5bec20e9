"""fluidbed_jax: differentiable, jit-compiled particle-resolved DNS of gas-fluidized beds in JAX."""

from ._version import __version__ as __version__

from .api import Config as Config
from .api import ConfigError as ConfigError
from .api import RunFileError as RunFileError
from .api import Scene as Scene
from .api import SimulationError as SimulationError
from . import closures as closures
from . import ib as ib
from . import particles as particles
from . import references as references
from .api import advance as advance
from .api import analyze as analyze
from .api import initial_state as initial_state
from .api import load_config as load_config
from .api import make_step as make_step
from .api import open_run as open_run
from .api import params_from_config as params_from_config
from .api import run as run
from .api import run_config as run_config
from .api import scene_from_config as scene_from_config
from .api import write_xdmf as write_xdmf
from .coupled import BedParams as BedParams
from .coupled import BedState as BedState
from .fluid.step import FluidParams as FluidParams
from .fluid.step import FluidState as FluidState
from .grid import Grid as Grid
from .ib import IBParams as IBParams
from .ib import IBState as IBState
from .particles import ParticleParams as ParticleParams
from .particles import ParticleState as ParticleState
