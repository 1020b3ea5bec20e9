"""Drag closures for unresolved (CFD-DEM) models, all in one normalisation.

Conventions
-----------
Every closure here is a function ``F(porosity, reynolds)`` returning the dimensionless drag in
**convention A** (van der Hoef, Beetstra & Kuipers 2005; Beetstra et al. 2007):

    F_A = |F_d| / (3 pi mu d U_s),   U_s = eps |u - v|,   Re = rho d U_s / mu,

where ``u`` is the interstitial (fluid-phase averaged) gas velocity, ``v`` the particle velocity,
``eps`` the porosity (gas volume fraction), ``phi = 1 - eps`` the solid fraction, ``U_s`` the
superficial slip velocity, and ``F_d`` the *drag* force on one particle: the gas-solid force
without the part ``-V_p grad(p)`` that the locally averaged (mean) pressure gradient exerts.
``F_A -> 1`` for an isolated sphere in Stokes flow (``eps -> 1``, ``Re -> 0``).

Convention B (Tenneti et al. 2011; Zick & Homsy's ``K``) normalises the *total* force instead,
``F_B = |F_tot| / (3 pi mu d U_s)``.

The total gas-solid force (what the seed's Eq. 1 should read)
-------------------------------------------------------------
Kriebitzsch, van der Hoef & Kuipers (2013) write the force on particle ``i`` as
``F_g = F_d - V_p grad p`` (their Eq. 2) and state that their Eq. 1 is this *total* force; the
prefactor of Eq. 1 was damaged by text extraction ("3 pi mu d pi"). With the two-fluid momentum
balances of a homogeneous suspension (Anderson & Jackson 1967; Gidaspow 1994), with ``p`` the
pressure less its hydrostatic part ``rho g z`` and ``beta`` the interphase momentum-exchange
coefficient per unit volume,

    gas:    0 = -eps grad p - beta (u - v)           =>   -grad p = beta (u - v) / eps
    solid:  F_d = beta V_p (u - v) / (1 - eps)        (drag per particle)

so that

    F_g = F_d - V_p grad p = beta V_p (u - v) [1/(1 - eps) + 1/eps] = F_d / eps .

With ``F_d = 3 pi mu d eps (u - v) F_A`` (the definition above) this gives

    F_g = 3 pi mu d (u - v_i) F_A(eps, Re),        Re = rho d eps |u - v_i| / mu      (Eq. 1)

i.e. the total force carries *no* factor ``eps`` in front of ``(u - v_i)``; the drag alone is
``F_d = 3 pi mu d eps (u - v_i) F_A``. Equivalently ``F_B = F_A / eps``. In a homogeneous bed in
equilibrium, ``F_g`` balances the buoyant weight ``(rho_p - rho) g V_p`` of a particle (or its full
weight ``rho_p g V_p`` when ``p`` includes the hydrostatic part). ``beta`` follows from the same
identities: ``beta = 18 mu eps (1 - eps) F_A / d^2``.

Differentiability
-----------------
All closures are elementwise, jitted (one compilation per input shape and dtype) and
differentiable. Fractional powers ``x^q`` (``Re^0.687``, ``Re^-0.343`` after multiplying
through, ``phi^(1/2)``, ``phi^(1/3)``) go through a double-``where``
safe power: at exactly ``x = 0`` the value is exact and the gradient is 0 (the one-sided derivative,
when the exponent exceeds 1, and a finite stand-in for the infinite derivative otherwise), so
``jax.grad`` never returns NaN; for ``x > 0`` the gradient is exact.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp

from ..safemath import safe_norm as _norm
from ..tables import CLOSURE_NAMES

__all__ = [
    "CLOSURES",
    "beetstra",
    "beta",
    "drag_force",
    "ergun_wen_yu",
    "get_closure",
    "reynolds",
    "tang",
    "tenneti",
    "tenneti_total",
    "total_force",
]

ERGUN_WEN_YU_SWITCH = 0.8  # porosity at which seed Eq. 3 switches from Ergun to Wen & Yu


def _spow(x, q):
    """``x**q`` for ``x >= 0`` (``q > 0``) with a finite gradient at ``x = 0`` (double ``where``)."""
    pos = x > 0
    xs = jnp.where(pos, x, 1.0)
    return jnp.where(pos, jnp.exp(q * jnp.log(xs)), 0.0)


def _prepare(porosity, reynolds):
    eps, re = jnp.broadcast_arrays(jnp.asarray(porosity), jnp.asarray(reynolds))
    dtype = jnp.result_type(eps.dtype, re.dtype, jnp.float32)
    eps, re = eps.astype(dtype), re.astype(dtype)
    phi = jnp.maximum(1.0 - eps, 0.0)
    return eps, phi, jnp.maximum(re, 0.0)


@jax.jit
def ergun_wen_yu(porosity, reynolds):
    """Combined Ergun (eps < 0.8) and Wen & Yu (eps > 0.8) drag, seed Eq. 3 (Gidaspow 1994).

    ``F = eps^-3.65 (1 + 0.15 Re^0.687)`` for ``eps > 0.8`` (Wen & Yu 1966, with C_D of Schiller &
    Naumann); ``F = (150/18) phi/eps^2 + (1.75/18) Re/eps^2`` for ``eps <= 0.8`` (Ergun 1952).
    Derived from Gidaspow's ``beta`` via ``F_A = beta d^2 / (18 mu eps (1 - eps))``.

    The switch is discontinuous and the branches never meet: at ``eps = 0.8`` Ergun exceeds
    Wen–Yu for every Re, by 15.3 % at Re -> 0 (2.604 vs 2.258), least (by 0.076, 2.4 %) near
    Re = 3.9, and increasingly at large Re (linear vs Re^0.687 growth).

    Args:
        porosity: gas volume fraction eps, any shape.
        reynolds: ``rho d eps |u - v| / mu``, broadcastable against ``porosity``.
    Returns:
        F_A, convention A (drag only), broadcast shape.
    """
    eps, phi, re = _prepare(porosity, reynolds)
    wen_yu = jnp.power(eps, -3.65) * (1.0 + 0.15 * _spow(re, 0.687))
    ergun = (150.0 / 18.0) * phi / eps**2 + (1.75 / 18.0) * re / eps**2
    return jnp.where(eps > ERGUN_WEN_YU_SWITCH, wen_yu, ergun)


@jax.jit
def beetstra(porosity, reynolds):
    """Beetstra, van der Hoef & Kuipers (2007), AIChE J. 53, 489, monodisperse form (seed Eq. 4).

    ``F = 10 phi/eps^2 + eps^2 (1 + 1.5 sqrt(phi))
          + [0.413 Re / (24 eps^2)] (1/eps + 3 eps phi + 8.4 Re^-0.343) / (1 + 10^(3 phi) Re^-(1+4 phi)/2)``

    The first two terms are the Stokes-limit fit of van der Hoef et al. (2005) for random arrays.
    The inertial term is evaluated after multiplying numerator and denominator by
    ``Re^((1+4 phi)/2)``, which leaves only positive powers of Re (finite at Re = 0). Fitted to LBM
    data of random arrays for 0.1 <= phi <= 0.6 and Re <= 1000, on average within 10 %.

    Args/Returns: as :func:`ergun_wen_yu` (convention A).
    """
    eps, phi, re = _prepare(porosity, reynolds)
    stokes = 10.0 * phi / eps**2 + eps**2 * (1.0 + 1.5 * _spow(phi, 0.5))
    p = 0.5 * (1.0 + 4.0 * phi)
    a = 1.0 / eps + 3.0 * eps * phi
    num = a * _spow(re, 1.0 + p) + 8.4 * _spow(re, 0.657 + p)
    den = jnp.power(10.0, 3.0 * phi) + _spow(re, p)
    return stokes + (0.413 / 24.0) / eps**2 * num / den


@jax.jit
def tenneti_total(porosity, reynolds):
    """Tenneti, Garg & Subramaniam (2011), Int. J. Multiphase Flow 37, 1072, as published (convention B).

    ``F_B = F_isol/eps^3 + 5.81 phi/eps^3 + 0.48 phi^(1/3)/eps^4 + phi^3 Re_m (0.95 + 0.61 phi^3/eps^2)``,
    ``F_isol = 1 + 0.15 Re_m^0.687``, ``Re_m = eps |W| d / nu`` (identical to our ``Re``).
    The PR-DNS force includes the mean-pressure-gradient contribution, so this is the *total*
    force normalised by ``3 pi mu d eps |W|``. Validity 0.1 <= phi <= 0.5, 0.01 <= Re_m <= 300.
    """
    eps, phi, re = _prepare(porosity, reynolds)
    f_isol = 1.0 + 0.15 * _spow(re, 0.687)
    return (
        f_isol / eps**3
        + 5.81 * phi / eps**3
        + 0.48 * _spow(phi, 1.0 / 3.0) / eps**4
        + phi**3 * re * (0.95 + 0.61 * phi**3 / eps**2)
    )


@jax.jit
def tenneti(porosity, reynolds):
    """Tenneti, Garg & Subramaniam (2011) converted to convention A: ``F_A = eps F_B``.

    ``F_B`` (:func:`tenneti_total`) normalises the total force ``F_d / eps`` by the same
    ``3 pi mu d eps |W|``, and ``Re_m`` equals our ``Re``, so the conversion is the factor ``eps``
    alone. (Using ``F_B`` as if it were drag only overestimates the drag by ``1/eps``, 1.8x at
    eps = 0.563.)
    """
    eps = jnp.asarray(porosity)
    return jnp.broadcast_arrays(eps, jnp.asarray(reynolds))[0] * tenneti_total(porosity, reynolds)


@jax.jit
def tang(porosity, reynolds):
    """Tang, Peters, Kuipers, Kriebitzsch & van der Hoef (2015), AIChE J. 61, 688 (static arrays).

    ``F = 10 phi/eps^2 + eps^2 (1 + 1.5 sqrt(phi))
          + Re [0.11 phi (1 + phi) - 0.00456/eps^4 + (0.169 eps + 0.0644/eps^4) Re^-0.343]``

    Convention A. Fitted to immersed-boundary data of static random arrays (0.1 <= phi <= 0.6,
    Re up to 1000); at Re = 0 it is the Stokes limit of van der Hoef et al. (2005), the same first
    two terms as :func:`beetstra`. For phi -> 0 it gives ``1 - 0.00456 Re + 0.2334 Re^0.657``
    (F -> 1 at Re -> 0).
    """
    eps, phi, re = _prepare(porosity, reynolds)
    stokes = 10.0 * phi / eps**2 + eps**2 * (1.0 + 1.5 * _spow(phi, 0.5))
    lin = 0.11 * phi * (1.0 + phi) - 0.00456 / eps**4
    return stokes + re * lin + (0.169 * eps + 0.0644 / eps**4) * _spow(re, 0.657)


CLOSURES: dict[str, Callable] = {
    "ergun_wen_yu": ergun_wen_yu,
    "beetstra": beetstra,
    "tenneti": tenneti,
    "tang": tang,
}
assert tuple(CLOSURES) == CLOSURE_NAMES


def get_closure(closure) -> Callable:
    """A closure function from its name in :data:`CLOSURES`, or the function itself."""
    if callable(closure):
        return closure
    try:
        return CLOSURES[closure]
    except KeyError:
        raise ValueError(f"unknown drag closure {closure!r}; known: {sorted(CLOSURES)}") from None




def reynolds(porosity, slip_speed, diameter, density, viscosity):
    """``Re = rho d eps |u - v| / mu`` (superficial slip), the argument of every closure here."""
    return density * diameter * porosity * slip_speed / viscosity


@partial(jax.jit, static_argnames=("closure",))
def drag_force(closure, porosity, slip_velocity, diameter, density, viscosity):
    """Per-particle drag ``F_d = 3 pi mu d eps F_A(eps, Re) (u - v)``, N.

    Args:
        closure: name in :data:`CLOSURES` or a function ``F_A(eps, Re)``.
        porosity: eps at each particle, shape ``(...)``.
        slip_velocity: ``u - v`` (interstitial gas minus particle velocity), m/s, shape ``(..., 3)``.
        diameter: d, m; density: gas rho, kg/m^3; viscosity: gas mu, Pa s (scalars or ``(...)``).
    Returns:
        ``(..., 3)`` drag force excluding the ``-V_p grad p`` part.
    """
    f = get_closure(closure)
    eps = jnp.asarray(porosity)
    w = jnp.asarray(slip_velocity)
    re = reynolds(eps, _norm(w), diameter, density, viscosity)
    coef = 3.0 * jnp.pi * viscosity * diameter * eps * f(eps, re)
    return _trailing(coef) * w


@partial(jax.jit, static_argnames=("closure",))
def total_force(closure, porosity, slip_velocity, diameter, density, viscosity, pressure_gradient=None):
    """Total gas-solid force on each particle, N.

    With ``pressure_gradient`` (``grad p`` at the particle, Pa/m, shape ``(..., 3)``) this is
    ``F_d - V_p grad p`` (seed Eq. 2, what DEM codes apply). Without it, the homogeneous-suspension
    equilibrium form ``F_d / eps = 3 pi mu d F_A (u - v)`` is returned (the derived Eq. 1; see the
    module docstring). The buoyancy of the hydrostatic pressure is included only if the supplied
    ``grad p`` contains it.
    """
    fd = drag_force(closure, porosity, slip_velocity, diameter, density, viscosity)
    if pressure_gradient is None:
        return fd / _trailing(jnp.asarray(porosity))
    vp = jnp.pi * jnp.asarray(diameter) ** 3 / 6.0
    return fd - _trailing(vp) * jnp.asarray(pressure_gradient)


def _trailing(x):
    """Give a per-particle array ``(...)`` a trailing axis to multiply ``(..., 3)`` vectors."""
    return x[..., None] if x.ndim else x


@partial(jax.jit, static_argnames=("closure",))
def beta(closure, porosity, slip_speed, diameter, density, viscosity):
    """Interphase momentum-exchange coefficient ``beta = 18 mu eps (1 - eps) F_A / d^2``, kg/(m^3 s).

    ``slip_speed`` is ``|u - v|`` (interstitial). The drag per unit volume is ``beta (u - v)``
    and per particle ``beta V_p (u - v) / (1 - eps)``.
    """
    f = get_closure(closure)
    eps = jnp.asarray(porosity)
    re = reynolds(eps, jnp.asarray(slip_speed), diameter, density, viscosity)
    return 18.0 * viscosity * eps * (1.0 - eps) * f(eps, re) / jnp.asarray(diameter) ** 2

