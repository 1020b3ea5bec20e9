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


SCHEME_HELP = ("immersed-boundary forcing: carried (the last step's marker forces enter the predictor; steady force "
               "free of dt) or direct (Uhlmann's, no memory)")


def ib_options(precision="float32", mdf=3, tol=1e-4):
    """The immersed-boundary options shared by the sphere cases (CLI ``(name, type, default, help)``)."""
    return [
        ("kernel", str, "roma3", "roma3 or peskin4"),
        ("scheme", str, "carried", SCHEME_HELP),
        ("retraction", float, -1.0, "inward marker retraction r_d in grid spacings; -1: calibrated at the case's d/h "
         "(carried scheme) or 0.3 (direct, Breugem 2012)"),
        ("mdf", int, mdf, "forcing iterations (1 = Uhlmann's direct forcing, >1 multidirect)"),
        ("precision", str, precision, "float32 or float64"),
    ] + ([("tol", float, tol, "steady state: relative change of the force per chunk")] if tol else [])


def resolve_retraction(retraction, d_over_dx, kernel, scheme):
    """The retraction a case runs with: ``retraction`` if >= 0, else the calibrated one at ``d_over_dx``
    (carried scheme; ValueError outside the table) or 0.3 (direct)."""
    from ..ib.retraction import DIRECT_RETRACTION, calibrated_retraction

    if retraction >= 0:
        return float(retraction)
    if scheme == "direct":
        return DIRECT_RETRACTION
    try:
        return calibrated_retraction(d_over_dx, kernel)
    except ValueError as e:
        raise ValueError(f"--retraction -1 (calibrated): {e}") from None


def time_step_options(default_help):
    """``--u-dt-over-h`` and ``--viscous`` of the steady cases."""
    return [
        ("u_dt_over_h", float, 0.0, "time step as U dt / h, U the superficial velocity (one third of the code's CFL "
         f"number); 0: {default_help}"),
        ("viscous", str, "explicit", "viscous term: explicit, or crank-nicolson (lifts the viscous time-step limit)"),
    ]
