"""Every ``fluidbed validate`` case through the command line at a tiny size: it exits 0 and prints
one JSON object with the documented keys, finite measurements, and, where the tiny size still has
a tight reference, the reference met. (Each case's accuracy at full size is tested elsewhere:
tests/test_ib_validation.py, tests/test_cfd_dem.py, tests/test_collisions.py, ...)"""

import json
import math

import pytest

from fluidbed_jax.cases import CASES
from fluidbed_jax.cli import main

KEYS = {"case", "params", "measured", "reference", "error", "wall_s"}

# the tiny options of each case, and a check that still holds at that size (None: finite only)
TINY = {
    # second order in space: 2.5e-3 at n = 16 (1.0e-2 at 8, 6.4e-4 at 32)
    "taylor-green": ([], lambda v: v["error"]["relative_l2"] < 4e-3),
    "duct": (["--aspect", "0", "--n", "8"], lambda v: v["measured"]["mean_velocity_ratio"] == pytest.approx(1 + 2 / 64, rel=1e-8)),
    "sc-array": (["--d-over-dx", "4.5", "--tol", "1e-3", "--mdf", "1"], None),  # d/h 4.47: in the calibrated table
    "random-array": (["--spheres", "4", "--d-over-dx", "4", "--tol", "1e-2", "--mdf", "1"], None),
    "suspension": (["--spheres", "32", "--d-over-dx", "4.5", "--time", "0.0004"], None),
    "sphere": (["--re", "20", "--d-over-dx", "4", "--box", "3", "--tol", "1e-2", "--mdf", "1"], None),
    "settling": (["--d-over-dx", "4", "--box", "3", "--height", "8"], None),
    "ten-cate": (["--d-over-dx", "3", "--retraction", "0.3"], None),  # below the calibrated table's d/h
    # the three-parameter hard-sphere model: e_n of a head-on impact to 1e-10
    "collision": (["--angle", "0"], lambda v: abs(v["measured"]["en"] - 0.97) < 1e-10),
    # a fixed bed: Ergun's gradient to round-off in the homogeneous interior once the gas is steady
    "packed-bed": (["--steps", "100"], lambda v: abs(v["error"]["relative_to_ergun"]) < 1e-10),
    "min-fluidization": (["--layers", "9", "--ramp-time", "0.01"], None),
    # Newton's law with the closure, first order in dt: 1e-5 relative at dt = 1e-5 s
    "settling-cfddem": (["--time", "0.01"], lambda v: abs(v["error"]["final_relative"]) < 1e-4),
}


def _finite(x):
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(_finite(v) for v in x)
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return True
    return math.isfinite(x)


def test_every_case_has_a_tiny_setting():
    assert set(TINY) == set(CASES)


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(TINY))
def test_validate_case_through_the_cli(case, capsys):
    args, check = TINY[case]
    assert main(["validate", case, *args, "--json"]) == 0
    v = json.loads(capsys.readouterr().out)
    assert set(v) == KEYS and v["case"] == case
    assert v["measured"] and _finite(v["measured"]), v["measured"]
    if check is not None:
        assert check(v), v
