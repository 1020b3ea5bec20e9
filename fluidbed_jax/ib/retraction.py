"""The calibrated marker retraction ``r_d(d/h)`` of the carried scheme.

The regularised delta kernel spreads the no-slip condition over about one grid spacing on either side
of the marker shell, so a sphere whose markers sit on its surface acts larger than it is, by a
fraction of ``h`` (Breugem, J. Comput. Phys. 231, 2012; Tang, Kriebitzsch, Peters, van der Hoef &
Kuipers, Int. J. Multiphase Flow 62, 2014, calibrate the same effect as a hydrodynamic diameter). The
carried scheme holds no-slip at the shell exactly at a steady state, whatever ``dt``, so the steady
drag depends only on where the shell sits: moving the markers inward by ``r_d`` grid spacings
corrects the effective diameter. ``r_d`` is calibrated per ``d/h`` so that the steady drag of static
random arrays (phi = 0.437, Re = 33.3, 64 spheres, three packings, roma3, float32) equals the
grid-converged drag, 0.980 x Beetstra (Richardson extrapolation of r_d = 0.3 h runs at d/9.9, 13.9
and 20, apparent order 2.5; see :data:`SOURCE`). The table is interpolated linearly in ``d/h`` and
no value is given outside it.
"""

# the table and its interpolation live at the bottom floor (fluidbed_jax.tables), where the config reads them
from ..tables import DIRECT_RETRACTION as DIRECT_RETRACTION
from ..tables import RETRACTION_KERNEL as KERNEL
from ..tables import RETRACTION_SOURCE as SOURCE
from ..tables import RETRACTION_TABLE as TABLE
from ..tables import calibrated_retraction as calibrated_retraction
from ..tables import retraction_range as table_range
