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

