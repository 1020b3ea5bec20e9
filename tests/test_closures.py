"""Drag closures (convention A), force helpers, and the published reference data.

Hand computations from the published formulas are written out in the docstrings so that the
numbers can be checked without the code.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax import references as ref
from fluidbed_jax.closures import drag

G = 9.81
SEED = ref.SEED


def _needed_f(eps, u0, d, rho_p, rho, mu):
    """F_A that balances the buoyant weight: 3 pi mu d U0 F_A / eps = (rho_p - rho) g V_p."""
    vp = math.pi * d**3 / 6
    return eps * (rho_p - rho) * G * vp / (3 * math.pi * mu * d * u0)


def test_equilibrium_force_and_the_seed_deficit():
    """Seed bed: eps = 0.563, U0 = 0.5 m/s, d = 1 mm, rho_p = 1000, air (1.2, 1.8e-5).

    Needed: F_A = 0.563 * 998.8 * 9.81 * 5.236e-10 / (3 pi 1.8e-5 1e-3 0.5) = 34.05.
    Beetstra at Re = rho d U0 / mu = 33.33: 10 phi/eps^2 = 13.787, eps^2 (1 + 1.5 sqrt(phi)) = 0.631,
    inertial term 7.822, F = 22.24: 65 % of the need (a 35 % deficit). At the seed's printed
    Re = 35.3 (which its own numbers do not give) F = 22.71, 2/3 of the need: the seed's ~33 %.
    """
    eps, u0, d = SEED.porosity_dns, SEED.superficial_velocity, SEED.diameter
    need = _needed_f(eps, u0, d, SEED.particle_density, SEED.gas_density, SEED.gas_viscosity)
    assert need == pytest.approx(34.05, abs=0.01)
    re = SEED.reynolds
    assert re == pytest.approx(33.33, abs=0.01)
    f = float(drag.beetstra(eps, re))
    assert f == pytest.approx(22.240, abs=1e-3)
    assert f / need == pytest.approx(22.240 / 34.05, abs=2e-4)  # 0.6532: 65 %, the hand computation above
    assert float(drag.beetstra(eps, SEED.reynolds_quoted)) / need == pytest.approx(2 / 3, abs=0.002)

    # the same balance through the force helpers: gas at rest-particles slip U0/eps upward
    slip = jnp.array([0.0, 0.0, u0 / eps])
    args = (eps, slip, d, SEED.gas_density, SEED.gas_viscosity)
    weight = (SEED.particle_density - SEED.gas_density) * G * SEED.particle_volume
    ftot = drag.total_force(lambda e, r: jnp.full_like(r, need), *args)
    np.testing.assert_allclose(np.asarray(ftot), [0.0, 0.0, weight], rtol=1e-12, atol=1e-20)
    fz = float(drag.total_force("beetstra", *args)[2])
    assert fz / weight == pytest.approx(f / need, rel=1e-12)
    # explicit pressure gradient of the homogeneous suspension, -grad p = beta (u - v) / eps
    b = drag.beta("beetstra", eps, u0 / eps, d, SEED.gas_density, SEED.gas_viscosity)
    fp = drag.total_force("beetstra", *args, pressure_gradient=-b * slip / eps)
    np.testing.assert_allclose(np.asarray(fp), np.asarray(drag.total_force("beetstra", *args)), rtol=1e-12)
    # and beta reproduces the per-particle drag: F_d = beta V_p (u - v) / (1 - eps)
    fd = drag.drag_force("beetstra", *args)
    np.testing.assert_allclose(np.asarray(fd), np.asarray(b * SEED.particle_volume * slip / (1 - eps)), rtol=1e-12)


def test_seed_constants():
    """The paper's quoted numbers agree with each other: 2000 spheres of 1 mm in 14.8 x 5.6 mm at the
    quoted heights give the quoted DNS porosity, the packed bed's ~0.40 and the DEM bed's looser-than-
    packed 0.52 (a wrong count, diameter, cross-section or height breaks one of them)."""
    assert SEED.bed_porosity(SEED.bed_height_dns) == pytest.approx(SEED.porosity_dns, abs=0.002)
    assert SEED.bed_porosity(SEED.packed_height) == pytest.approx(0.404, abs=1e-3)
    assert SEED.bed_porosity(SEED.bed_height_dem) == pytest.approx(0.518, abs=1e-3)


def test_dilute_and_stokes_limits():
    """F -> 1 for an isolated sphere at Re -> 0; Beetstra and Tang reduce to van der Hoef et al.
    (2005) at Re = 0; single-sphere inertia within 20 % of Schiller–Naumann up to Re = 100."""
    for name, f in drag.CLOSURES.items():
        assert float(f(1.0, 0.0)) == pytest.approx(1.0, abs=1e-14), name
        assert float(f(1.0 - 1e-9, 1e-9)) == pytest.approx(1.0, abs=1e-3), name
    phi = jnp.array([0.05, 0.2, 0.4, 0.6])
    eps = 1 - phi
    vdh = 10 * phi / eps**2 + eps**2 * (1 + 1.5 * jnp.sqrt(phi))
    np.testing.assert_allclose(np.asarray(drag.beetstra(eps, 0.0)), np.asarray(vdh), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(drag.tang(eps, 0.0)), np.asarray(vdh), rtol=1e-14)
    re = jnp.array([0.1, 1.0, 10.0, 100.0])
    sn = ref.schiller_naumann_f(re)
    for f in (drag.beetstra, drag.tang):
        np.testing.assert_allclose(np.asarray(f(1.0, re)), np.asarray(sn), rtol=0.2)
    np.testing.assert_allclose(np.asarray(drag.tenneti(1.0, re)), np.asarray(sn), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(drag.ergun_wen_yu(1.0, re)), np.asarray(sn), rtol=1e-14)


def test_ergun_wen_yu_switch_is_discontinuous():
    """At eps = 0.8: Ergun (150/18)(0.2)/0.64 = 2.604 vs Wen–Yu 0.8^-3.65 = 2.258 at Re = 0;
    Ergun is above Wen–Yu for every Re (closest, by 0.076, near Re = 3.9)."""
    re = jnp.concatenate([jnp.zeros(1), jnp.logspace(-3, 3, 601)])
    below = drag.ergun_wen_yu(0.8, re)
    above = drag.ergun_wen_yu(0.8 + 1e-12, re)
    assert float(below[0] / above[0]) == pytest.approx(2.604167 / 2.257988, rel=1e-4)
    gap = np.asarray(below - above)
    # closed form of the least gap: g(Re) = 150/18 * 0.2/0.64 + 1.75/18 * Re/0.64 - 0.8^-3.65 (1 + 0.15 Re^0.687)
    # has g'(Re*) = 0 at Re* = (0.8^-3.65 * 0.15 * 0.687 * 0.64 * 18 / 1.75)^(1/0.313); the 601-point
    # grid (2.3 % steps) finds it to ~1e-5 (g'' ~ 0.01 there)
    wy = 0.8**-3.65
    re_star = (wy * 0.15 * 0.687 * 0.64 * 18 / 1.75) ** (1 / 0.313)
    g_star = 150 / 18 * 0.2 / 0.64 + 1.75 / 18 * re_star / 0.64 - wy * (1 + 0.15 * re_star**0.687)
    assert re_star == pytest.approx(3.9, abs=0.1)
    assert gap.min() == pytest.approx(g_star, abs=1e-4) and g_star > 0


def test_tenneti_convention_conversion():
    """Tenneti et al. (2011) published form (B), evaluated by hand:

    phi = 0.2, Re = 0:   1/0.8^3 + 5.81*0.2/0.8^3 + 0.48*0.2^(1/3)/0.8^4 + 0
                       = 1.953125 + 2.269531 + 0.685317 = 4.907973
    phi = 0.4, Re = 100: (1 + 0.15*100^0.687)/0.6^3 + 5.81*0.4/0.6^3 + 0.48*0.4^(1/3)/0.6^4
                       + 0.4^3*100*(0.95 + 0.61*0.4^3/0.6^2)
                       = 21.059628 + 10.759259 + 2.728912 + 6.774044 = 41.321843
    phi = 0.3, Re = 10:  5.042597 + 5.081633 + 1.338308 + 0.265575 = 11.728113
    Convention A is eps times these (Re_m = eps |W| d / nu is our Re).
    """
    cases = [(0.2, 0.0, 4.907973), (0.4, 100.0, 41.321843), (0.3, 10.0, 11.728113)]
    for phi, re, fb in cases:
        assert float(drag.tenneti_total(1 - phi, re)) == pytest.approx(fb, rel=1e-6)
        assert float(drag.tenneti(1 - phi, re)) == pytest.approx((1 - phi) * fb, rel=1e-6)
    # mistaking F_B for drag only (the error of some public ports) overestimates by 1/eps
    assert float(drag.tenneti_total(0.563, 33.3) / drag.tenneti(0.563, 33.3)) == pytest.approx(1 / 0.563)


def test_published_spot_values():
    """Hand evaluations of the published formulas.

    Beetstra, eps = 0.563, Re = 100/3: 13.786837 + 0.631272 + 7.822149 = 22.240258.
    Beetstra, phi = 0.3, Re = 500: 6.122449 + 0.892576 + 53.193890 = 60.208915.
    Tang, phi = 0.4, Re = 200: 11.111111 + 0.701526 + 200*(0.11*0.4*1.4 - 0.00456/0.6^4)
        + (0.169*0.6 + 0.0644/0.6^4)*200^0.657 = 11.111111 + 0.701526 + 5.282963 + 19.440417
        = 36.536017.
    Ergun, eps = 0.5, Re = 10: (150/18)*0.5/0.25 + (1.75/18)*10/0.25 = 16.666667 + 3.888889.
    Wen–Yu, eps = 0.9, Re = 10: 0.9^-3.65 (1 + 0.15*10^0.687) = 1.468976 * 1.729611 = 2.540758.
    """
    assert float(drag.beetstra(0.563, 100 / 3)) == pytest.approx(22.240258, rel=1e-7)
    assert float(drag.beetstra(0.7, 500.0)) == pytest.approx(60.208915, rel=1e-7)
    assert float(drag.tang(0.6, 200.0)) == pytest.approx(36.536017, rel=1e-7)
    assert float(drag.ergun_wen_yu(0.5, 10.0)) == pytest.approx(20.555556, rel=1e-7)
    assert float(drag.ergun_wen_yu(0.9, 10.0)) == pytest.approx(2.540758, rel=1e-6)


def test_gradients_finite_and_vectorised():
    """Finite gradients at Re = 0 and eps = 1; elementwise broadcasting; float32 stays float32.

    The grid holds (eps, Re) = (0.6, 20 +- 1e-6) for a finite-difference check of d/dRe."""
    eps = jnp.array([0.4, 0.563, 0.6, 0.79, 0.81, 1.0])
    re = jnp.array([[0.0], [1e-8], [1.0], [20.0 - 1e-6], [20.0], [20.0 + 1e-6], [900.0]])  # (7, 1)
    ee, rr = jnp.broadcast_arrays(eps, re)
    for name, f in drag.CLOSURES.items():
        out = f(eps, re)
        assert out.shape == (7, 6)
        np.testing.assert_allclose(np.asarray(out), np.asarray(f(ee.ravel(), rr.ravel())).reshape(7, 6), rtol=1e-15)
        grad = jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1))))
        ge, gr = (np.asarray(g).reshape(7, 6) for g in grad(ee.ravel(), rr.ravel()))
        assert np.all(np.isfinite(ge)) and np.all(np.isfinite(gr)), name
        fd = (float(out[5, 2]) - float(out[3, 2])) / 2e-6  # smooth there: the gradient is right
        assert gr[4, 2] == pytest.approx(fd, rel=1e-6), name
        assert f(jnp.float32(0.5), jnp.float32(10.0)).dtype == jnp.float32
    # the drag force helper vectorises over particles and points along the slip
    w = jnp.array([[0.0, 0.0, 1.0], [0.3, -0.4, 0.0], [0.0, 0.0, 0.0]])
    fd = drag.drag_force("tang", jnp.array([0.5, 0.6, 0.7]), w, 1e-3, 1.2, 1.8e-5)
    assert fd.shape == (3, 3)
    np.testing.assert_allclose(np.asarray(fd[2]), 0.0)
    f1, w1 = np.asarray(fd[1]), np.asarray(w[1])
    assert f1 @ w1 > 0 and abs(np.cross(f1, w1)[2]) < 1e-20
    # total force with one porosity for all particles or one each, with and without grad p
    vp = math.pi * 1e-9 / 6
    gp = jnp.tile(jnp.array([0.0, 0.0, -9.81 * 1.2]), (3, 1))  # hydrostatic gradient: buoyancy
    for e in (jnp.array([0.5, 0.6, 0.7]), 0.6):
        fdr = np.asarray(drag.drag_force("tang", e, w, 1e-3, 1.2, 1.8e-5))
        ft = np.asarray(drag.total_force("tang", e, w, 1e-3, 1.2, 1.8e-5))
        np.testing.assert_allclose(ft, fdr / np.reshape(e, (-1, 1)), rtol=1e-14)
        fp = np.asarray(drag.total_force("tang", e, w, 1e-3, 1.2, 1.8e-5, pressure_gradient=gp))
        np.testing.assert_allclose(fp, fdr + np.array([0.0, 0.0, 9.81 * 1.2 * vp]), rtol=1e-14, atol=1e-25)
    g = jax.jit(jax.grad(lambda x: drag.drag_force("beetstra", 0.5, x, 1e-3, 1.2, 1.8e-5).sum()))(w)
    assert np.all(np.isfinite(np.asarray(g)))
    with pytest.raises(ValueError, match="unknown drag closure"):
        drag.get_closure("wen-yu")


def test_zick_homsy_table_and_series():
    phi, k = ref.ZICK_HOMSY_SC_PHI, ref.ZICK_HOMSY_SC_K
    np.testing.assert_allclose(np.asarray(ref.zick_homsy_sc(phi)), k, rtol=1e-13)  # nodes exact
    # the dilute series: Hasimoto within 0.04 % at the first node; Sangani–Acrivos within
    # 0.02 % at the first two and 0.06 % at phi = 0.125
    assert float(ref.hasimoto_sc(0.027)) == pytest.approx(2.008, rel=4e-4)
    sa = np.asarray(ref.sangani_acrivos_sc(phi[:3]))
    np.testing.assert_allclose(sa, k[:3], rtol=6.5e-4)
    # between nodes the interpolant follows the dilute series where that is accurate
    for p in (0.005, 0.02, 0.1):
        assert float(ref.zick_homsy_sc(p)) == pytest.approx(float(ref.sangani_acrivos_sc(p)), rel=1e-3)
    assert float(ref.zick_homsy_sc(0.0)) == pytest.approx(1.0, abs=1e-14)
    assert np.all(np.diff(np.asarray(ref.zick_homsy_sc(jnp.linspace(0, 0.5236, 200)))) > 0)
    assert np.isnan(float(ref.zick_homsy_sc(0.53)))


def test_schiller_naumann():
    cd = np.asarray(ref.schiller_naumann_cd(jnp.array([50.0, 100.0, 200.0])))
    np.testing.assert_allclose(cd, [1.538, 1.092, 0.806], atol=5e-4)
