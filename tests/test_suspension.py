"""The freely evolving suspension: the spheres' mean velocity held at zero while each sphere moves."""

import json

import pytest

from fluidbed_jax.cli import main


@pytest.mark.slow
def test_suspension_holds_the_mean_slip(capsys):
    """32 free spheres at phi = 0.3 in a periodic box at d/5, 150 steps: the uniform force that balances
    the mean gas force and weight keeps the spheres' mean velocity at zero (to float32 round-off of
    the velocities it sums, ~1e-7 of the slip) while each sphere moves (granular temperature > 0);
    the gas-phase slip Reynolds number is the one asked for (the box mean is held to round-off)."""
    assert main(["validate", "suspension", "--phi", "0.3", "--spheres", "32", "--d-over-dx", "5", "--time", "0.003",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    m = out["measured"]
    u_s = 33.3 * 1.8e-5 / (1.2 * 1e-3)
    assert abs(m["mean_particle_velocity_z"]) < 1e-6 * u_s
    assert m["granular_temperature"] > 0
    assert m["re_slip"] == pytest.approx(33.3, rel=1e-5)
    assert {"force_over_weight", "ratio_eq1", "granular_temperature", "F"} <= set(m)
    assert out["reference"]["beetstra"] == pytest.approx(11.60, rel=1e-3)  # Beetstra F_A(0.7, 33.3)


@pytest.mark.slow
def test_quiet_heavy_spheres_feel_the_static_drag_of_their_arrangement():
    """Heavy, quiet spheres (rho_p / rho_f = 833, granular temperature ~1e-3 U_s^2) feel the static
    drag of their instantaneous arrangement: at phi = 0.3, Re = 20, d/8, 27 spheres, the moving drag
    averaged over +-0.01 s equals, within 3 %, the steady drag of the same spheres held fixed
    (measured 1.097 moving against 1.107 static x Beetstra at 0.3 s, 0.976 against 0.968 at 0.4 s).
    So the moving suspension's excess over the random start's static drag (1.14 x for the seed
    means) is its evolved arrangement, not motion. The 3 % allows the arrangement's drift within
    the window (the spheres move ~0.1 d in 0.01 s at this temperature) and the static solve's 1e-4
    tolerance; a drag that motion raised or lowered by 3 % or more fails it. The seed is fixed but
    the trajectory is chaotic (round-off differs between machines): the equality holds for whatever
    arrangement the run reaches."""
    from fluidbed_jax.cases import suspension
    from fluidbed_jax.cases.suspension import frozen_drag

    r = suspension(phi=0.3, re=20.0, d_over_dx=8.0, spheres=27, seed=1, time=0.3, keep_positions=True)
    assert r["measured"]["granular_temperature_over_us2"] < 0.01
    f = frozen_drag(r, 0.3)
    assert f["converged"] and f["t"] == pytest.approx(0.3, abs=1e-6)
    assert f["moving_over_beetstra"] == pytest.approx(f["static_over_beetstra"], rel=0.03), f
