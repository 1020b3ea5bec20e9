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
def test_quiet_heavy_suspension_feels_the_static_drag(capsys):
    """27 free spheres (rho_p/rho_f 833) at phi = 0.3, Re = 20, d/8, the beds' dt = 1e-5 s, the carried
    default, 0.4 s: spheres this heavy stay quiet (granular temperature ~1e-3 U_s^2), so the drag is
    the static one, and it must lie within the static laws' own spread, 0.85-1.10 x Beetstra (Tenneti
    0.953, Tang 1.051 at this state). The mean is over 0.2-0.4 s: the box's mean drag swings by
    +-15 % over ~0.1 s after the start, so a 0.1-0.2 s window gives 1.01 or 1.12 x from round-off
    alone (float32 run with and without float64 enabled); over 0.2-0.4 s those give 0.991 and 1.009 x
    (docs/results/ib_accuracy.md, the freely evolving suspension)."""
    assert main(["validate", "suspension", "--phi", "0.3", "--re", "20", "--d-over-dx", "8", "--spheres", "27",
                 "--time", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    m = out["measured"]
    assert out["params"]["inner_fluid"] == "co-moving integral"
    assert m["granular_temperature_over_us2"] < 0.01
    ratio = m["F"] / out["reference"]["beetstra"]
    assert 0.85 <= ratio <= 1.10, ratio
