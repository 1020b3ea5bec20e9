"""Immersed-boundary spheres (Uhlmann 2005 direct forcing) on the MAC grid."""

from .forcing import direct_forcing as direct_forcing
from .forcing import marker_kinematics as marker_kinematics
from .forcing import marker_offsets as marker_offsets
from .forcing import sphere_force_torque as sphere_force_torque
from .kernels import KERNELS as KERNELS
from .kernels import peskin4 as peskin4
from .kernels import roma3 as roma3
from .markers import MarkerLayout as MarkerLayout
from .markers import auto_marker_count as auto_marker_count
from .markers import fibonacci_sphere as fibonacci_sphere
from .step import IBParams as IBParams
from .step import IBScene as IBScene
from .step import IBState as IBState
from .step import Spheres as Spheres
from .step import init_ib_state as init_ib_state
from .step import make_ib_step as make_ib_step
from .transfer import Stencil as Stencil
from .transfer import MarkerSupport as MarkerSupport
from .transfer import interpolate as interpolate
from .transfer import interpolate_all as interpolate_all
from .transfer import make_stencils as make_stencils
from .transfer import spread as spread
from .transfer import spread_all as spread_all
