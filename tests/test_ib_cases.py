"""Settling sphere in a closed box: the IB drag against Schiller–Naumann, with the confinement
bounded by the Stokes-flow wall factor (Haberman & Sayre 1958), and the terminal state independent of the density ratio.

(The periodic-box ``sphere`` case has no such bound at finite Re: the wake of the upstream image
lowers the approach velocity — measured C_D = 0.88 x Schiller–Naumann at Re = 20 in a 4 d box, d/6 —
so it is reported with its box size, not tested against the unbounded value.)"""

import pytest

from fluidbed_jax.cases.settling import settling
from fluidbed_jax.cases.sphere import schiller_naumann


@pytest.mark.slow
def test_settling_sphere_terminal_velocity_depends_on_ga_and_box_alone():
    """At a given Galileo number and box the terminal state does not depend on the density ratio:
    rho_p / rho_f = 4 and 1.05 (below the ~1.2 where Uhlmann's explicit inner-fluid form goes
    unstable) reach the same terminal Re, to the 0.5 % a plateau read over the last 2 d allows
    (measured: 11.886 and 11.891). A force the coupling leaves at constant velocity (a buoyancy
    counted twice or not at all, an inner-fluid term that does not vanish) shifts the lighter
    sphere's terminal velocity by rho_f / (rho_p - rho_f) of its weight, 20 times the shift of
    the heavier one. The walls raise the drag: the factor over Schiller–Naumann is above
    1 and below the Stokes-flow wall factor (measured 1.026 against 1.52)."""
    res = {r: settling(d_over_dx=6, rho_ratio=r, ga=20.0, box=6.0, height=20.0) for r in (4.0, 1.05)}
    re_t = {r: out["measured"]["re_terminal"] for r, out in res.items()}
    assert re_t[1.05] == pytest.approx(re_t[4.0], rel=5e-3), re_t
    for r, out in res.items():
        # 20 d tall: terminal (Re changes by 2e-4 over its last 2 d; in a 12 d box by 3 %)
        assert abs(out["measured"]["re_change_last_2d"]) < 0.005, (r, out["measured"])
        # C_D(measured) / C_D_SN(Re_t), with Ga^2 = (3/4) C_D Re^2 at terminal velocity
        factor = 4.0 / 3.0 * 20.0**2 / re_t[r] ** 2 / schiller_naumann(re_t[r])
        assert 1.0 < factor < out["reference"]["confinement_factor_stokes"], (r, factor)


@pytest.mark.slow
def test_ten_cate_settling_in_liquid_converges_toward_the_experiment():
    """A sphere settling in silicon oil at rho_p / rho_f = 1.16-1.17 (ten Cate et al. 2002) with the
    default forcing (carried, the inner fluid's momentum integrated on the grid following the sphere,
    the calibrated retraction), against the measured peak speed (their Table 2): the free-sphere
    coupling stays stable below the ~1.2 of the explicit rigid-body form, E3 (Re 11.6) and E4 (Re 32)
    are within 3 % at d/8 (measured +1.0 % and +0.7 %), and E4 is closer at d/8 than at d/6 (+2.8 %;
    docs/results/ib_accuracy.md, ten Cate's settling sphere). With the inner momentum taken over a fixed
    volume E4 was +12.2 % and +7.8 %."""
    from fluidbed_jax.cases.settling import ten_cate

    e3 = ten_cate("E3", d_over_dx=8.0)["error"]["u_max_relative"]
    e6 = ten_cate("E4", d_over_dx=6.0)["error"]["u_max_relative"]
    e8 = ten_cate("E4", d_over_dx=8.0)["error"]["u_max_relative"]
    assert abs(e3) < 0.03, e3
    assert abs(e8) < abs(e6) < 0.06, (e6, e8)
    assert abs(e8) < 0.03, e8
