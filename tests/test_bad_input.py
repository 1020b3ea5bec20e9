"""Bad input, fuzzed: whatever a user puts in a config, a positions file, a run file or an output
path, the program answers with one ``error:`` line naming what is wrong, exit status 2, no
traceback, and no file in the working directory created or changed (checked by listing the whole
directory, with sizes and modification times, before and after)."""

import contextlib
import io as _io
import os
import stat

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from fluidbed_jax.cli import main
from fluidbed_jax.config import Config, ConfigError, from_dict

GOOD = {
    "run": {"name": "b", "steps": 10, "dt": 1e-5, "chunk": 5},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
    "particles": {"count": 4},
}
SCHEMA = Config().to_dict()
KEYS = [(s, k) for s, kv in SCHEMA.items() for k in kv]


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else ("-inf" if v == -float("inf") else repr(v)))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return repr(v)


def _toml(d):
    return "".join(f"[{s}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in kv.items()) for s, kv in d.items())


def _listing(d):
    return {p: (os.stat(p).st_size, os.stat(p).st_mtime_ns) for p in sorted(map(str, d.rglob("*")))}


def _cli(argv, workdir):
    """``main(argv)`` in ``workdir``: exit status and stderr lines; the directory must not change."""
    before = _listing(workdir)
    err = _io.StringIO()
    old = os.getcwd()
    os.chdir(workdir)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse errors
                code = exc.code
    finally:
        os.chdir(old)
    assert _listing(workdir) == before, argv
    return code, err.getvalue().strip().splitlines()


def _assert_refused(code, lines, *words):
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "Traceback" not in lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])


# values of every TOML type, and out-of-range numbers, for any key
WRONG = st.one_of(
    st.text(max_size=6),
    st.integers(min_value=-10**6, max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.lists(st.integers(min_value=-3, max_value=3), max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3),
    st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), max_size=2),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(KEYS), value=WRONG)
@example(key=("particles", "diameter"), value=5.643803094122362e102)  # once overflowed the solid-fraction check
@example(key=("domain", "size"), value=[0.0, 0.0, 0.0])  # once divided by a zero spacing before the checks ran
def test_any_key_any_value_is_accepted_or_refused_by_name(key, value):
    """The loader either accepts a value or raises ConfigError naming the key; never another
    exception (a TypeError from a comparison, a numpy error, ...)."""
    sec, k = key
    d = {s: dict(kv) for s, kv in GOOD.items()}
    d.setdefault(sec, {})[k] = value
    try:
        from_dict(d)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg.strip()
        # the message names the key, or (for cross-checks) a key of the same section or the run
        assert f"{sec}." in msg or f"[{sec}]" in msg or "run.dt" in msg or "domain" in msg or "particles." in msg, msg


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(KEYS), value=WRONG)
def test_cli_plan_of_a_fuzzed_config(tmp_path_factory, key, value):
    """Through ``fluidbed plan``: exit 0 or one error line with exit 2, nothing written."""
    work = tmp_path_factory.mktemp("plan")
    sec, k = key
    d = {s: dict(kv) for s, kv in GOOD.items()}
    d.setdefault(sec, {})[k] = value
    (work / "c.toml").write_text(_toml(d))
    code, lines = _cli(["plan", "c.toml"], work)
    if code != 0:
        _assert_refused(code, lines)


def test_unparsable_toml_and_unknown_sections(tmp_path):
    (tmp_path / "a.toml").write_text("[run]\nsteps = = 3\n")
    _assert_refused(*_cli(["run", "a.toml"], tmp_path), "a.toml")
    (tmp_path / "b.toml").write_text(_toml({**GOOD, "fluids": {"x": 1}}))
    _assert_refused(*_cli(["run", "b.toml"], tmp_path), "[fluids]")
    _assert_refused(*_cli(["run", "missing.toml"], tmp_path), "missing.toml")


@pytest.mark.parametrize(
    "positions,words",
    [
        (np.array([[0.002, 0.0015, 0.002], [0.0024, 0.0015, 0.002], [0.001, 0.001, 0.005], [0.003, 0.002, 0.006]]), ["overlap"]),
        (np.array([[0.002, 0.0015, 0.002], [0.0037, 0.0015, 0.002], [0.001, 0.001, 0.005], [0.003, 0.002, 0.006]]), ["box"]),
        (np.zeros((3, 3)), ["3", "particles.count = 4"]),
        (np.zeros((4, 2)), ["shape"]),
        (np.array([[np.nan, 0.0015, 0.002]] * 4), ["finite"]),
    ],
    ids=["overlapping", "out-of-box", "wrong-count", "wrong-shape", "nan"],
)
def test_bad_positions_file(tmp_path, positions, words):
    np.save(tmp_path / "x.npy", positions)
    d = {**GOOD, "particles": {"count": 4, "init": "file", "positions_file": "x.npy"}}
    (tmp_path / "c.toml").write_text(_toml(d))
    _assert_refused(*_cli(["run", "c.toml", "--out", "o.h5", "--no-progress"], tmp_path), *words)


def test_positions_file_that_is_not_numpy(tmp_path):
    (tmp_path / "x.npy").write_text("not an array\n")
    d = {**GOOD, "particles": {"count": 4, "init": "file", "positions_file": "x.npy"}}
    (tmp_path / "c.toml").write_text(_toml(d))
    _assert_refused(*_cli(["run", "c.toml", "--out", "o.h5", "--no-progress"], tmp_path), "particles.positions_file")


def test_packed_start_never_overwrites_a_positions_file(tmp_path):
    """``init = "packed"`` caches its packing in ``positions_file`` when one is named; a file there
    that the packer did not write (no protocol file beside it) is the user's and is refused, not
    settled anew over (the directory listing, sizes and times included, is unchanged)."""
    np.save(tmp_path / "mine.npy", np.array([[0.002, 0.0015, 0.002], [0.001, 0.001, 0.005], [0.003, 0.002, 0.006], [0.002, 0.001, 0.007]]))
    # (a protocol other than the default, whose caches from before protocol files are still read)
    d = {**GOOD, "particles": {"count": 4, "init": "packed", "positions_file": "mine.npy", "packing_restitution": 0.1}}
    (tmp_path / "c.toml").write_text(_toml(d))
    _assert_refused(*_cli(["run", "c.toml", "--out", "o.h5", "--no-progress"], tmp_path), "mine.npy", "overwritten", "init = 'file'")


def _foreign_and_truncated(tmp_path):
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["data"] = np.zeros(3)
    (tmp_path / "text.h5").write_text("hello\n")
    with h5py.File(tmp_path / "full.h5", "w") as f:
        f["data"] = np.zeros(100000)
    raw = (tmp_path / "full.h5").read_bytes()
    (tmp_path / "truncated.h5").write_bytes(raw[: len(raw) // 3])
    (tmp_path / "full.h5").unlink()
    (tmp_path / "c.toml").write_text(_toml(GOOD))
    return ("foreign.h5", "text.h5", "truncated.h5", "absent.h5")


def test_restart_from_a_foreign_truncated_or_absent_file(tmp_path):
    for name in _foreign_and_truncated(tmp_path):
        _assert_refused(*_cli(["run", "c.toml", "--restart", name, "--no-progress"], tmp_path), name)


def test_analyze_and_xdmf_of_a_foreign_truncated_or_absent_file(tmp_path):
    for name in _foreign_and_truncated(tmp_path):
        _assert_refused(*_cli(["analyze", name], tmp_path), name)
        _assert_refused(*_cli(["xdmf", name], tmp_path), name)


def test_unwritable_output_directory(tmp_path):
    """An output whose folder cannot be made (its parent is a file: refused to root as well) is
    refused by name and the file in its way is left as it was; a read-only folder likewise where
    permissions bind (not for root)."""
    text = _toml(GOOD)
    (tmp_path / "c.toml").write_text(text)
    _assert_refused(*_cli(["run", "c.toml", "--out", "c.toml/o.h5", "--no-progress"], tmp_path), "c.toml/o.h5")
    assert (tmp_path / "c.toml").read_text() == text
    if os.geteuid() == 0:
        return
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        _assert_refused(*_cli(["run", "c.toml", "--out", "ro/o.h5", "--no-progress"], tmp_path), "ro/o.h5")
    finally:
        ro.chmod(stat.S_IRWXU)


def test_output_that_is_not_h5_or_exists(tmp_path):
    (tmp_path / "c.toml").write_text(_toml(GOOD))
    _assert_refused(*_cli(["run", "c.toml", "--out", "o.txt", "--no-progress"], tmp_path), "o.txt")
    (tmp_path / "o.h5").write_bytes(b"precious")
    _assert_refused(*_cli(["run", "c.toml", "--out", "o.h5", "--no-progress"], tmp_path), "o.h5", "exists")
    (tmp_path / "d.h5").mkdir()
    _assert_refused(*_cli(["run", "c.toml", "--out", "d.h5", "--no-progress"], tmp_path), "d.h5")


def test_bad_arguments(tmp_path):
    (tmp_path / "c.toml").write_text(_toml(GOOD))
    for argv in (["run"], ["frobnicate"], ["validate", "nope"], ["validate", "duct", "--aspect", "x"],
                 ["validate", "sphere", "--boundary", "open"], ["validate", "sphere", "--boundary", "inflow", "--length", "6",
                                                              "--upstream", "5.5"],
                 ["validate", "ten-cate", "--width", "20"],
                 ["analyze", "r.h5", "--every", "0"], ["analyze", "r.h5", "--t-start", "0.5", "--t-end", "0.2"],
                 ["sensitivity", "c.toml", "--objective", "kinetic_energy"],
                 ["sensitivity", "c.toml", "--objective", "nope", "--wrt", "fluid.viscosity"],
                 ["sensitivity", "c.toml", "--objective", "kinetic_energy", "--wrt", "fluid.nope"]):
        code, lines = _cli(argv, tmp_path)
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), (argv, lines)


def test_output_below_a_file(tmp_path):
    """An output whose directory cannot be made (a file stands in its way): refused, nothing written."""
    (tmp_path / "c.toml").write_text(_toml(GOOD))
    _assert_refused(*_cli(["run", "c.toml", "--out", "c.toml/o.h5", "--no-progress"], tmp_path), "c.toml/o.h5")
