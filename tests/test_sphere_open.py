"""The open box of the isolated-sphere case (uniform inflow at x = 0, outflow at x = L, periodic
sides): mass conservation through every cross-section, and the drag against the standard drag curve.

The accuracy study (length, width and resolution series extrapolated to the unbounded sphere) is
``benchmarks/isolated_sphere.py`` (docs/results/ib_accuracy.md, the isolated sphere); here a tiny box
checks what must hold at any size."""

import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.cases._arrays import steady_periodic
from fluidbed_jax.ib.retraction import calibrated_retraction


@pytest.fixture(scope="module")
def open_box():
    # d/4, a 3 d wide, 6 d long box, Re 20, the sphere 2 d behind the inflow face
    n, box, length = 12, 3.0, 6.0
    return steady_periodic([[2.0, 1.5, 1.5]], 0.5, (length, box, box), (2 * n, n, n), density=1.0, viscosity=1.0 / 20,
                           velocity=1.0, retraction=calibrated_retraction(4.0), scheme="carried", dtype="float32",
                           tol=1e-3, inflow=True)


def test_open_box_carries_the_inflow_through_every_cross_section(open_box):
    """A divergence-free field with walls nowhere and a uniform inflow of U through x = 0: the volume
    flux through every face plane normal to x is U W^2, to float32 round-off, and the outflow face
    lets it out (no hold, no periodic wrap)."""
    u = np.asarray(open_box["state"].fluid.vel[0], np.float64)  # faces along x: (nx + 1, ny, nz)
    h = open_box["grid"].spacing
    flux = u.sum(axis=(1, 2)) * h[1] * h[2]
    assert u.shape[0] == open_box["grid"].shape[0] + 1
    np.testing.assert_allclose(flux, 9.0, rtol=2e-5)
    # the wake reaches the outflow face: slower on the axis than beside it
    out = u[-1]
    assert out[6, 6] < out[0, 0]


def test_open_box_drag_is_the_isolated_spheres_plus_blockage(open_box):
    """In a 3 d wide box the lateral images block 9 % of the cross-section: the drag exceeds the
    unbounded sphere's (Clift, Grace & Weber: 2.735 at Re 20) and stays below the 1/(1 - blockage)^2
    = 1.20 of a uniform speed-up of the whole approach flow (measured at d/6.5: +7 % at 4 d wide,
    +1.2 % at 6 d)."""
    from fluidbed_jax.references import clift_grace_weber_cd

    cd = open_box["force_mean"] / (0.5 * jnp.pi / 4)
    ratio = float(cd / clift_grace_weber_cd(20.0))
    blockage = (np.pi / 4) / 9.0
    assert open_box["converged"]
    assert 1.0 < ratio < 1.0 / (1.0 - blockage) ** 2, ratio


@pytest.mark.slow
def test_isolated_sphere_at_the_beds_resolution_and_dt_meets_the_standard_drag_curve():
    """Re 20 at the beds' d/6.5 and U dt/h (0.0325), in an open box wide and long enough that the box
    costs under 0.3 % (docs/results/ib_accuracy.md: the lateral images +0.2 % at 12 d, the inflow face
    flat from 8 d upstream, the outflow face flat from 6 d downstream): C_D within 3 % of Clift, Grace
    & Weber (2.735), the target of the calibration (measured −1.8 %, the calibrated retraction's
    dilute error at d/6.5)."""
    from fluidbed_jax.cases.sphere import sphere

    out = sphere(re=20.0, d_over_dx=6.5, box=12.0, length=20.0, upstream=8.0, boundary="inflow", mdf=1, tol=1e-5,
                 u_dt_over_h=0.0325)
    assert out["params"]["converged"]
    assert abs(out["error"]["cd_relative"]) < 0.03, out["measured"]["cd"]
