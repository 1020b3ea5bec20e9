"""Helpers shared by validation cases."""

from __future__ import annotations

import jax

PRECISIONS = ("float32", "float64")


def require_precision(precision: str):
    if precision not in PRECISIONS:
        raise ValueError(f"--precision {precision!r}: must be one of {', '.join(PRECISIONS)}")
    if precision == "float64" and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def result(case, params, measured, reference, error, wall_s):
    return {"case": case, "params": params, "measured": measured, "reference": reference, "error": error, "wall_s": wall_s}
