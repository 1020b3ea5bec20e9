"""Every ``fluidbed validate`` case through the command line at a tiny size, in the default suite: it
exits 0 and prints one JSON object with the documented keys and finite measurements, and a value
of it meets a reference with a tolerance that follows from the method's error at that size (for the
immersed boundary, first order in h/d: within h/d of the reference, plus the spread of the
published laws where several apply). Each case's accuracy at full size is tested elsewhere
(tests/test_ib_validation.py, tests/test_cfd_dem.py, tests/test_collisions.py, ...).

The cases run once (:func:`results`). All but ``IN_PROCESS`` run in a second process with XLA's
LLVM optimisation off (``FAST_COMPILE``): their cost is compilation (over 90 % of it), which that
halves, and their steps are too few for the slower code to matter. The values agree with the
optimised build's to round-off (settling's terminal Re: 8.99750343654304 against ...3054)."""

import json
import math
import os
import subprocess
import sys
import time

import pytest

from fluidbed_jax.cases import CASES

FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
# each case through the CLI's entry point, its stdout one JSON line per case (the test process's jax settings)
RUNNER = """
import contextlib, io, json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
from fluidbed_jax.cli import main
for case, args in json.loads(sys.argv[1]).items():
    out, t0 = io.StringIO(), time.perf_counter()
    with contextlib.redirect_stdout(out):
        rc = main(["validate", case, *args, "--json"])
    print(json.dumps({"case": case, "rc": rc, "out": out.getvalue(), "s": time.perf_counter() - t0}), flush=True)
"""

KEYS = {"case", "params", "measured", "reference", "error", "wall_s"}

# the tiny options of each case, and a check that holds at that size
TINY = {
    # second order in space: 2.5e-3 at n = 16 (1.0e-2 at 8, 6.4e-4 at 32)
    "taylor-green": ([], lambda v: v["error"]["relative_l2"] < 4e-3),
    "duct": (["--aspect", "0", "--n", "8"], lambda v: v["measured"]["mean_velocity_ratio"] == pytest.approx(1 + 2 / 64, rel=1e-8)),
    # d/h 4.47 (in the calibrated table): K within h/d = 0.22 of Zick & Homsy (measured -0.146)
    "sc-array": (["--d-over-dx", "4.5", "--tol", "1e-3", "--mdf", "1"], lambda v: abs(v["error"]["K_relative"]) < 0.22),
    # 4 spheres at d/4: within h/d = 0.25 of Beetstra, plus the static laws' spread of 0.15 (measured +0.22)
    "random-array": (["--spheres", "4", "--d-over-dx", "4", "--tol", "1e-2", "--mdf", "1"],
                     lambda v: abs(v["error"]["F_relative_beetstra"]) < 0.40),
    # 32 spheres at d/4.5 over 40 steps: within h/d = 0.22 of Beetstra plus the laws' spread (measured -0.09)
    "suspension": (["--spheres", "32", "--d-over-dx", "4.5", "--time", "0.0004"],
                   lambda v: abs(v["error"]["F_relative_beetstra"]) < 0.37),
    # Re 20 at d/4 in a periodic box of 3 d: within h/d = 0.25 of Clift, Grace & Weber (measured +0.088)
    "sphere": (["--re", "20", "--d-over-dx", "4", "--box", "3", "--tol", "1e-2", "--mdf", "1"],
               lambda v: abs(v["error"]["cd_relative"]) < 0.25),
    # the walls of a 3 d box only slow the sphere: its Re below the unbounded one, by less than half (measured -0.26)
    "settling": (["--d-over-dx", "4", "--box", "3", "--height", "8"],
                 lambda v: -0.5 < v["error"]["re_terminal_relative_unbounded"] < 0),
    # d/3, below the calibrated table's d/h: the peak within h/d = 1/3 of the measured one (measured -0.18)
    "ten-cate": (["--d-over-dx", "3", "--retraction", "0.3"], lambda v: abs(v["error"]["u_max_relative"]) < 1 / 3),
    # the three-parameter hard-sphere model: e_n of a head-on impact to 1e-10
    "collision": (["--angle", "0"], lambda v: abs(v["measured"]["en"] - 0.97) < 1e-10),
    # a fixed bed: Ergun's gradient to round-off in the homogeneous interior once the gas is steady
    "packed-bed": (["--u0", "0.1", "--steps", "100"], lambda v: abs(v["error"]["relative_to_ergun"]) < 1e-10),
    # the stack's interior porosity is the simple-cubic 1 - pi/6 (it has just begun to lift: 1.7e-5 off); its
    # ends need a faster gas than the homogeneous U_mf (+13.6 % at 18 layers, the share doubling at 9) and the
    # fast ramp lags (measured +0.33)
    "min-fluidization": (["--layers", "9", "--ramp-time", "0.01"],
                         lambda v: abs(v["measured"]["porosity"] - (1 - math.pi / 6)) < 1e-3
                         and 0 < v["error"]["u_mf_relative"] < 0.5),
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


# cases whose steps cost more than their compilation saves at O0 (min-fluidization: 34.9 s at O0,
# 26 s at O2): run in the test process, with XLA's optimisation, while the others run in the second
IN_PROCESS = ("min-fluidization",)


@pytest.fixture(scope="module")
def results():
    """Each case's exit status and JSON. Printed with ``-s``: the wall time of all twelve together,
    and each case's own."""
    import contextlib
    import io

    from fluidbed_jax.cli import main

    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + FAST_COMPILE).strip())
    t0 = time.perf_counter()
    fast = {c: a for c, (a, _) in sorted(TINY.items()) if c not in IN_PROCESS}
    p = subprocess.Popen([sys.executable, "-c", RUNNER, json.dumps(fast)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    out = {}
    try:
        for case in IN_PROCESS:
            buf, t1 = io.StringIO(), time.perf_counter()
            with contextlib.redirect_stdout(buf):
                rc = main(["validate", case, *TINY[case][0], "--json"])
            out[case] = {"case": case, "rc": rc, "out": buf.getvalue(), "s": time.perf_counter() - t1}
        stdout, stderr = p.communicate(timeout=600)
    finally:
        p.kill()
    assert p.returncode == 0, stderr[-3000:]
    out.update({r["case"]: r for r in map(json.loads, stdout.splitlines())})
    print(f"validate cases: {time.perf_counter() - t0:.1f} s for {len(out)}:",
          ", ".join(f"{c} {r['s']:.1f}" for c, r in sorted(out.items())))
    return out


@pytest.mark.parametrize("case", sorted(TINY))
def test_validate_case_through_the_cli(case, results):
    args, check = TINY[case]
    r = results[case]
    assert r["rc"] == 0
    v = json.loads(r["out"])
    assert set(v) == KEYS and v["case"] == case
    assert v["measured"] and _finite(v["measured"]), v["measured"]
    assert check(v), v


def test_a_case_that_goes_unstable_exits_1_with_its_message(monkeypatch, capsys):
    """A case's run that fails (a non-finite force, named with its step) is one message and exit
    status 1, not a traceback."""
    from fluidbed_jax import cases
    from fluidbed_jax.cli import main

    def unstable(**kw):
        raise RuntimeError("non-finite sphere force after step 140")

    monkeypatch.setitem(cases.CASES, "sc-array", (unstable, cases.CASES["sc-array"][1]))
    assert main(["validate", "sc-array", "--json"]) == 1
    err = capsys.readouterr().err
    assert "validate sc-array: non-finite sphere force after step 140" in err and "Traceback" not in err
