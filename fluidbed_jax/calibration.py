"""Calibrating a correction to a DEM drag closure on the a-priori DNS dataset.

Kriebitzsch et al. (2013) end with the remedy they suggest: "a modification of the gas-solid force
calculation is required, for instance by adding fluctuations or including the effect of the granular
temperature". Here the closure's drag is multiplied by a smooth positive factor of the particle's
local solid fraction ``phi = 1 - eps`` and its dimensionless local granular temperature
``T* = theta / U0^2`` (``theta`` the particle's squared velocity fluctuation about the mean velocity of
the particles of its coarse cell, per component: :func:`fluidbed_jax.analysis.analyze_snapshot`'s
``velocity_fluctuation_sq``):

    c(phi, T*) = exp(a0 + a1 phi + a2 T*),

so that the corrected total force by the paper's Eq. 1 is ``c F_d / eps``. The coefficients
``(a0, a1, a2)`` minimise the mean squared difference between the corrected closure force and the
DNS force on every particle of every analysed snapshot (vertical components, divided by the squared
mean DNS force), by Levenberg–Marquardt (Gauss–Newton steps with the residuals' Jacobian by ``jax.jacfwd``, damped
toward gradient descent where a step does not lower the loss). With
``a1 = a2 = 0`` fixed the fit is the constant ``drag_scale`` of the CFD-DEM model. The coefficients
are what ``cfd_dem.correction`` takes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

FORMS = {"constant": 1, "porosity": 2, "porosity-temperature": 3}


def correction(coef, porosity, temperature):
    """``exp(a0 + a1 (1 - eps) + a2 T*)`` for ``coef = (a0[, a1[, a2]])``; broadcasts."""
    coef = jnp.concatenate([jnp.asarray(coef), jnp.zeros(3 - jnp.shape(coef)[0], jnp.result_type(coef))])
    return jnp.exp(coef[0] + coef[1] * (1.0 - porosity) + coef[2] * temperature)


def dataset_arrays(a: xr.Dataset, closure: str, filt: str = "exact") -> dict:
    """The arrays a fit needs from an analysis dataset (``fluidbed analyze``'s ``RUN_analysis.nc``)."""
    if closure not in list(a["closure"].values):
        raise ValueError(f"closure {closure!r}: the analysis has {', '.join(map(str, a['closure'].values))}")
    if filt not in list(a["filter"].values):
        raise ValueError(f"filter {filt!r}: the analysis has {', '.join(map(str, a['filter'].values))}")
    u0 = float(a.attrs.get("superficial_velocity", 0.0))
    if not u0 > 0:
        raise ValueError("the analysis has no superficial velocity (superficial_velocity attribute): T* = theta / U0^2 needs one")
    z = list(a["xyz"].values).index("z")
    sel = dict(closure=closure, filter=filt)
    return {
        "F_dns": np.asarray(a["F_dns"].values[..., z], np.float64).ravel(),
        "F_dem": np.asarray(a["F_dem"].sel(**sel).values[..., z], np.float64).ravel(),
        "porosity": np.asarray(a["porosity"].sel(filter=filt).values, np.float64).ravel(),
        "temperature": np.asarray(a["velocity_fluctuation_sq"].values, np.float64).ravel() / u0**2,
    }


def fit(data: dict, form: str = "porosity-temperature") -> dict:
    """Least-squares coefficients of :func:`correction` on ``data`` (:func:`dataset_arrays`).

    Returns ``{"form", "coefficients": [a0, a1, a2], "loss_before", "loss_after", "eq1_total_before",
    "eq1_total_after", "gradient_norm", "iterations", "success", "samples"}`` (``success``: the steps
    stopped moving, or no step lowers the loss any more: a minimum to round-off): the losses are the mean squared
    differences over the squared mean DNS force, ``eq1_total`` the ratio of the means
    ``<c F_dem> / <F_dns>`` (the paper's metric; 1 after a good fit).
    """
    if form not in FORMS:
        raise ValueError(f"form {form!r}: allowed {', '.join(FORMS)}")
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    k = FORMS[form]
    f_dns, f_dem = jnp.asarray(data["F_dns"]), jnp.asarray(data["F_dem"])
    eps, tstar = jnp.asarray(data["porosity"]), jnp.asarray(data["temperature"])
    scale = jnp.mean(f_dns) ** 2

    def loss(coef):
        return jnp.mean((f_dns - correction(coef, eps, tstar) * f_dem) ** 2) / scale

    def residual(coef):
        return (f_dns - correction(coef, eps, tstar) * f_dem) / jnp.sqrt(scale * f_dns.shape[0])

    @jax.jit
    def gauss_newton(x, lam):
        r, J = residual(x), jax.jacfwd(residual)(x)
        A = J.T @ J
        step = jnp.linalg.solve(A + lam * jnp.diag(jnp.diag(A)), -J.T @ r)
        return x + step, loss(x + step)

    x0 = jnp.zeros(k)
    x, fx, lam, it, converged = x0, loss(x0), 1e-3, 0, False
    while it < 100 and lam <= 1e12:
        it += 1
        xn, fn = gauss_newton(x, lam)
        if fn <= fx:  # accepted: toward Gauss-Newton
            converged = float(jnp.max(jnp.abs(xn - x))) < 1e-13
            x, fx, lam = xn, fn, lam / 10
            if converged:
                break
        else:  # rejected: toward gradient descent
            lam *= 10
    coef = np.zeros(3)
    coef[:k] = np.asarray(x)
    c = np.asarray(correction(jnp.asarray(coef), eps, tstar))
    return {"form": form, "coefficients": coef.tolist(), "loss_before": float(loss(x0)), "loss_after": float(fx),
            "eq1_total_before": float(np.mean(data["F_dem"]) / np.mean(data["F_dns"])),
            "eq1_total_after": float(np.mean(c * data["F_dem"]) / np.mean(data["F_dns"])),
            "gradient_norm": float(jnp.linalg.norm(jax.grad(loss)(x))), "iterations": it,
            "success": converged or lam > 1e12, "samples": int(f_dns.shape[0])}


def calibrate(analysis, closure: str = "beetstra", filt: str = "exact", forms=tuple(FORMS)) -> dict:
    """Fit every form in ``forms`` on an analysis dataset (or the path of one)."""
    a = xr.open_dataset(analysis, engine="h5netcdf") if not isinstance(analysis, xr.Dataset) else analysis
    try:
        data = dataset_arrays(a, closure, filt)
    finally:
        if not isinstance(analysis, xr.Dataset):
            a.close()
    out = {"closure": closure, "filter": filt, "fits": {f: fit(data, f) for f in forms}}
    out["mean_porosity"] = float(np.mean(data["porosity"]))
    out["mean_temperature"] = float(np.mean(data["temperature"]))
    out["drag_scale_for_eq1"] = float(np.mean(data["F_dns"]) / np.mean(data["F_dem"]))
    return out


__all__ = ["FORMS", "calibrate", "correction", "dataset_arrays", "fit"]
