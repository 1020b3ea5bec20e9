"""Settling sphere in a closed box: the IB drag against Schiller–Naumann, with the confinement
bounded by the Stokes-flow wall factor (Haberman & Sayre 1958). Walls raise the drag, and less at
finite Re than in Stokes flow, so the drag factor of the confined sphere lies between 1 and that
factor (plus the few-per-cent IB excess at these d/h: docs/results/validation.md).

(The periodic-box ``sphere`` case has no such bound at finite Re: the wake of the upstream image
lowers the approach velocity — measured C_D = 0.88 x Schiller–Naumann at Re = 20 in a 4 d box, d/6 —
so it is reported with its box size, not tested against the unbounded value.)"""

import pytest

from fluidbed_jax.cases.settling import settling
from fluidbed_jax.cases.sphere import schiller_naumann


@pytest.mark.slow
@pytest.mark.parametrize("rho_ratio", [4.0, 1.05])
def test_settling_sphere_terminal_velocity(rho_ratio):
    # 20 d tall: the sphere is terminal (Re changes by 2e-4 over its last 2 d; in a 12 d box by 3 %).
    # At rho_p / rho_f = 1.05, below the ~1.2 where Uhlmann's explicit inner-fluid form goes unstable,
    # the same band holds: the terminal velocity depends on Ga and the box alone.
    out = settling(d_over_dx=6, rho_ratio=rho_ratio, ga=20.0, box=6.0, height=20.0)
    re_t = out["measured"]["re_terminal"]
    # drag factor implied by the measured terminal Re: C_D(measured) / C_D_SN(Re_t), with
    # Ga^2 = (3/4) C_D Re^2 at terminal velocity
    cd_meas = 4.0 / 3.0 * 20.0**2 / re_t**2
    factor = cd_meas / schiller_naumann(re_t)
    assert 1.0 < factor < out["reference"]["confinement_factor_stokes"] * 1.05, (factor, re_t)
    assert abs(out["measured"]["re_change_last_2d"]) < 0.005  # terminal before the floor is felt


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
