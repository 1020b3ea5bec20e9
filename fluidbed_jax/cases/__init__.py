"""Named validation cases for ``fluidbed validate CASE``.

Each case is a function of keyword options returning the JSON-ready dict
``{"case", "params", "measured", "reference", "error", "wall_s"}``. ``CASES`` maps the CLI name to
``(function, options)``, where ``options`` lists ``(name, type, default, help)``.
"""

from __future__ import annotations

from .cfd_dem_cases import MINFLUID_OPTIONS, PACKED_OPTIONS, SETTLING_OPTIONS, min_fluidization, packed_bed, settling_cfddem
from .collision import OPTIONS as _COLLISION_OPTIONS
from .collision import collision
from .duct import OPTIONS as _DUCT_OPTIONS
from .duct import duct
from .random_array import OPTIONS as _RA_OPTIONS
from .random_array import random_array
from .sc_array import OPTIONS as _SC_OPTIONS
from .sc_array import sc_array
from .settling import OPTIONS as _SETTLING_OPTIONS
from .settling import TEN_CATE_OPTIONS, settling, ten_cate
from .suspension import OPTIONS as _SUSPENSION_OPTIONS
from .suspension import suspension
from .sphere import OPTIONS as _SPHERE_OPTIONS
from .sphere import sphere
from .taylor_green import OPTIONS as _TG_OPTIONS
from .taylor_green import taylor_green

CASES = {
    "taylor-green": (taylor_green, _TG_OPTIONS),
    "duct": (duct, _DUCT_OPTIONS),
    "sc-array": (sc_array, _SC_OPTIONS),
    "random-array": (random_array, _RA_OPTIONS),
    "suspension": (suspension, _SUSPENSION_OPTIONS),
    "sphere": (sphere, _SPHERE_OPTIONS),
    "settling": (settling, _SETTLING_OPTIONS),
    "ten-cate": (ten_cate, TEN_CATE_OPTIONS),
    "collision": (collision, _COLLISION_OPTIONS),
    "packed-bed": (packed_bed, PACKED_OPTIONS),
    "min-fluidization": (min_fluidization, MINFLUID_OPTIONS),
    "settling-cfddem": (settling_cfddem, SETTLING_OPTIONS),
}

__all__ = ["CASES", "collision", "min_fluidization", "packed_bed", "settling_cfddem", "duct", "random_array", "sc_array", "settling", "sphere", "suspension", "taylor_green", "ten_cate"]
