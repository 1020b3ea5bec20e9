"""Free-moving spheres: Newton–Euler with rotation, a fixed-substep soft-approximated hard-sphere
collision resolver (sphere–sphere and sphere–wall) and an O(N) neighbour search.

See :mod:`.resolver` for the step, :mod:`.contact` for the contact law and its calibration,
:mod:`.neighbours` for the cell list and :mod:`.hard_sphere` for the reference model.
"""

from .contact import contact_coefficients as contact_coefficients
from .contact import contact_force as contact_force
from .contact import normal_coefficients as normal_coefficients
from .hard_sphere import hard_sphere_collision as hard_sphere_collision
from .hard_sphere import hard_sphere_wall_collision as hard_sphere_wall_collision
from .neighbours import brute_force_pairs as brute_force_pairs
from .neighbours import cell_list as cell_list
from .neighbours import pairs_from_list as pairs_from_list
from .packing import lattice_positions as lattice_positions
from .packing import packing_fraction as packing_fraction
from .packing import settle_packing as settle_packing
from .resolver import contact_duration as contact_duration
from .resolver import did_escape as did_escape
from .resolver import did_overflow as did_overflow
from .resolver import init_state as init_state
from .resolver import jitted_advance as jitted_advance
from .resolver import kinetic_energy as kinetic_energy
from .resolver import make_advance as make_advance
from .resolver import overflow_reasons as overflow_reasons
from .resolver import particle_scene as particle_scene
from .resolver import reallocate as reallocate
from .resolver import step_checked as step_checked
from .state import OVERFLOW_BITS as OVERFLOW_BITS
from .state import Kinematics as Kinematics
from .state import NeighbourList as NeighbourList
from .state import PairHistory as PairHistory
from .state import ParticleParams as ParticleParams
from .state import ParticleScene as ParticleScene
from .state import ParticleState as ParticleState
from .state import WallHistory as WallHistory
from .state import add_walls as add_walls
from .state import check_params as check_params
from .state import faces_from_bc as faces_from_bc
