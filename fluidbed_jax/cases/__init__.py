"""Named validation cases for ``fluidbed validate CASE``.

Each case is a function of keyword options returning the JSON-ready dict
``{"case", "params", "measured", "reference", "error", "wall_s"}``. ``CASES`` maps the CLI name to
``(function, options)``, where ``options`` lists ``(name, type, default, help)``.
"""

from __future__ import annotations

from .duct import OPTIONS as _DUCT_OPTIONS
from .duct import duct
from .taylor_green import OPTIONS as _TG_OPTIONS
from .taylor_green import taylor_green

CASES = {
    "taylor-green": (taylor_green, _TG_OPTIONS),
    "duct": (duct, _DUCT_OPTIONS),
}

__all__ = ["CASES", "duct", "taylor_green"]
