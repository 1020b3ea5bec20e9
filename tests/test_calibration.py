"""The closure-correction fit recovers a known correction from a synthetic a-priori dataset."""

import numpy as np
import pytest
import xarray as xr

from fluidbed_jax.calibration import calibrate, dataset_arrays, fit


def _dataset(coef, n=400, seed=0, noise=0.0):
    rng = np.random.default_rng(seed)
    eps = rng.uniform(0.4, 0.9, (2, n))
    theta = rng.uniform(0.0, 0.05, (2, n)) * 0.25  # m^2/s^2 at U0 = 0.5 m/s: T* in [0, 0.05]
    f_dem = rng.uniform(0.5, 1.5, (2, n)) * 1e-5
    c = np.exp(coef[0] + coef[1] * (1 - eps) + coef[2] * theta / 0.25)
    f_dns = c * f_dem * (1 + noise * rng.standard_normal((2, n)))
    zeros = np.zeros((2, n, 2))
    F_dns = np.stack([zeros[..., 0], zeros[..., 1], f_dns], -1)
    F_dem = np.zeros((2, n, 2, 2, 3))
    F_dem[:, :, 1, 0, 2] = f_dem  # closure "beetstra", filter "exact"
    F_dem[:, :, 0, 0, 2] = 2 * f_dem  # another closure, to check the selection
    return xr.Dataset(
        {"F_dns": (("time", "particle", "xyz"), F_dns), "F_dem": (("time", "particle", "closure", "filter", "xyz"), F_dem),
         "porosity": (("time", "particle", "filter"), np.stack([eps, eps], -1)),
         "velocity_fluctuation_sq": (("time", "particle"), theta)},
        coords={"xyz": ["x", "y", "z"], "closure": ["ergun_wen_yu", "beetstra"], "filter": ["exact", "gaussian"]},
        attrs={"superficial_velocity": 0.5},
    )


def test_fit_recovers_a_known_correction():
    true = (0.2, 0.8, 3.0)
    out = calibrate(_dataset(true), "beetstra", "exact")
    full = out["fits"]["porosity-temperature"]
    np.testing.assert_allclose(full["coefficients"], true, atol=1e-6)
    assert full["loss_after"] < 1e-12 and full["eq1_total_after"] == pytest.approx(1.0, abs=1e-6)
    assert full["eq1_total_before"] < 0.6  # the uncorrected closure's force is too small
    # a constant factor is the least-squares drag scale: sum(F_dns F_dem) / sum(F_dem^2)
    data = dataset_arrays(_dataset(true), "beetstra", "exact")
    a0 = out["fits"]["constant"]["coefficients"]
    assert a0[1] == a0[2] == 0.0
    ls = np.sum(data["F_dns"] * data["F_dem"]) / np.sum(data["F_dem"] ** 2)
    assert np.exp(a0[0]) == pytest.approx(ls, rel=1e-8)


def test_fit_with_noise_and_bad_requests():
    out = fit(dataset_arrays(_dataset((0.1, 0.5, 0.0), n=4000, noise=0.05), "beetstra", "exact"), "porosity")
    np.testing.assert_allclose(out["coefficients"][:2], (0.1, 0.5), atol=0.03)  # 5 % noise, 8000 samples
    with pytest.raises(ValueError, match="closure 'tang'"):
        dataset_arrays(_dataset((0, 0, 0)), "tang")
    with pytest.raises(ValueError, match="form 'cubic'"):
        fit(dataset_arrays(_dataset((0, 0, 0)), "beetstra"), "cubic")


def test_calibrate_cli(tmp_path, capsys):
    import json

    from fluidbed_jax.cli import main

    path = tmp_path / "a.nc"
    _dataset((0.2, 0.8, 3.0)).to_netcdf(path, engine="h5netcdf")
    assert main(["calibrate", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["fits"]["porosity-temperature"]["coefficients"], (0.2, 0.8, 3.0), atol=1e-6)
    before = sorted(p.name for p in tmp_path.iterdir())
    for argv, words in ((["calibrate", str(tmp_path / "none.nc")], "not found"),
                        (["calibrate", str(path), "--closure", "tang"], "closure 'tang'")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and words in err and "Traceback" not in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == before
