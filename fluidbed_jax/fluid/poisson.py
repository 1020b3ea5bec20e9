"""Direct (fast-diagonalisation) solvers for the pressure Poisson and viscous Helmholtz problems.

The discrete Laplacian with the boundary conditions of :mod:`fluidbed_jax.grid` is a Kronecker sum
``L = Lx (+) Ly (+) Lz`` of 1-D second-difference matrices. Each 1-D matrix is symmetric, so
``L_a = Q_a diag(lam_a) Q_a^T`` with orthogonal ``Q_a`` (computed once, in float64, by ``numpy.linalg.eigh``
when the solver is built). Then ``(alpha + beta L) x = r`` is solved exactly by

    x = Q (r_hat / (alpha + beta (lam_x + lam_y + lam_z))),   r_hat = Q^T r,

three small dense matmuls forward and three back (Lynch, Rice & Thomas 1964, "fast diagonalisation";
the jax-cfd ``solve_fast_diag`` idea extended to walls and outflow). The eigenbases are exactly the
DCT-II basis (Neumann), the DCT-IV-like basis (Neumann–Dirichlet: wall below, outflow above), and the
Fourier basis (periodic), so this *is* the spectral solver, applied by matmul. On all-periodic grids the
same eigenvalues are applied by ``rfftn`` instead (``method="fft"``), which the benchmark
``benchmarks/fluid_step.py`` shows is faster there; on bounded boxes the dense matmuls beat the
FFT-based DCT of ``jax.scipy.fft`` on this machine (see ``../shared/DESIGN.md`` and RESULTS.md).

1-D operators (``h`` the spacing; rows scaled by ``1/h^2``):

* cell-centred, wall/inflow for pressure (Neumann): first/last diagonal ``-1``;
* cell-centred, outflow for pressure / wall for tangential velocity (Dirichlet on the face,
  ghost = -interior): ``-3``;
* face-located along a bounded axis: the two boundary faces are fixed (Dirichlet on the point) and
  decoupled, the ``N-1`` interior faces form the usual ``tridiag(1, -2, 1)``;
* periodic: the circulant ``tridiag(1, -2, 1)`` with corner entries.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..grid import INFLOW, OUTFLOW, PERIODIC, WALL, Grid

NEUMANN = "neumann"
DIRICHLET_FACE = "dirichlet_face"
DIRICHLET_POINT = "dirichlet_point"


def line_matrix(n: int, lo: str, hi: str, h: float) -> np.ndarray:
    """1-D second-difference matrix (float64) of ``n`` points with the given end conditions."""
    A = np.zeros((n, n))
    i = np.arange(n)
    A[i, i] = -2.0
    A[i[:-1], i[:-1] + 1] = 1.0
    A[i[1:], i[1:] - 1] = 1.0
    if lo == PERIODIC:
        A[0, n - 1] += 1.0
        A[n - 1, 0] += 1.0
    else:
        for end, kind in ((0, lo), (n - 1, hi)):
            if kind == NEUMANN:
                A[end, end] = -1.0
            elif kind == DIRICHLET_FACE:
                A[end, end] = -3.0
            elif kind == DIRICHLET_POINT:
                A[end, :] = 0.0
                A[:, end] = 0.0
            else:
                raise ValueError(f"unknown end condition {kind!r}")
    return A / (h * h)


_PRESSURE_END = {WALL: NEUMANN, INFLOW: NEUMANN, OUTFLOW: DIRICHLET_FACE}
_TANGENTIAL_END = {WALL: DIRICHLET_FACE, INFLOW: DIRICHLET_FACE, OUTFLOW: NEUMANN}


def pressure_line_matrices(grid: Grid) -> list[np.ndarray]:
    mats = []
    for a in range(3):
        lo, hi = grid.bc[a]
        if lo == PERIODIC:
            mats.append(line_matrix(grid.shape[a], PERIODIC, PERIODIC, grid.spacing[a]))
        else:
            mats.append(line_matrix(grid.shape[a], _PRESSURE_END[lo], _PRESSURE_END[hi], grid.spacing[a]))
    return mats


def velocity_line_matrices(grid: Grid, c: int) -> list[np.ndarray]:
    """1-D matrices of the Laplacian acting on increments of velocity component ``c``."""
    mats = []
    for a in range(3):
        lo, hi = grid.bc[a]
        h = grid.spacing[a]
        if lo == PERIODIC:
            mats.append(line_matrix(grid.shape[a], PERIODIC, PERIODIC, h))
        elif a == c:
            mats.append(line_matrix(grid.shape[a] + 1, DIRICHLET_POINT, DIRICHLET_POINT, h))
        else:
            mats.append(line_matrix(grid.shape[a], _TANGENTIAL_END[lo], _TANGENTIAL_END[hi], h))
    return mats


def _transform(Q0, Q1, Q2, x):
    """``x_ijk -> sum Q0_ia Q1_jb Q2_kc x_abc`` as three plain matmuls without transposes of ``x``.

    (axis 0: one (n0, n0) @ (n0, n1 n2) matmul; axis 1: a batched matmul over axis 0; axis 2:
    (n0 n1, n2) @ (n2, n2)). About 2x faster on XLA:CPU than tensordot + moveaxis. (XLA turns the
    broadcast batched matmul into a plain one plus a transpose back; a true batched matmul with ``Q1``
    repeated ``n0`` times saves ~0.6 ms per transform on 96 x 36 x 272 but embeds an ``n0 n1^2``
    constant -- 16 MB at 128^3 -- and adds ~0.5 s of compile there: not taken.)
    """
    n0, n1, n2 = x.shape
    x = (Q0 @ x.reshape(n0, n1 * n2)).reshape(n0, n1, n2)
    x = jnp.matmul(Q1[None], x)
    return (x.reshape(n0 * n1, n2) @ Q2.T).reshape(n0, n1, n2)


@dataclasses.dataclass(frozen=True, eq=False)
class FastDiagSolver:
    """Solves ``(alpha + beta L) x = r`` exactly for the Kronecker-sum operator ``L``.

    Built outside jit from float64 eigendecompositions; ``alpha``/``beta`` may be traced arrays, so the
    viscous Helmholtz problem keeps viscosity and time step differentiable.
    """

    Q: tuple  # three (n_a, n_a) orthogonal matrices, in the working dtype
    lam: tuple  # three (n_a,) eigenvalue vectors, float64 numpy

    @classmethod
    def from_matrices(cls, mats, dtype):
        Qs, lams = [], []
        for A in mats:
            lam, Q = np.linalg.eigh(A)
            Qs.append(np.asarray(Q, dtype=dtype))
            lams.append(lam)
        return cls(tuple(Qs), tuple(lams))

    def eigenvalue_sum(self):
        lx, ly, lz = self.lam
        return lx[:, None, None] + ly[None, :, None] + lz[None, None, :]

    def forward(self, r):
        return _transform(self.Q[0].T, self.Q[1].T, self.Q[2].T, r)

    def inverse(self, r):
        return _transform(self.Q[0], self.Q[1], self.Q[2], r)

    def solve(self, r, alpha, beta):
        lam = jnp.asarray(self.eigenvalue_sum(), dtype=r.dtype)
        return self.inverse(self.forward(r) / (alpha + beta * lam))

    def poisson(self, r, inv_lam):
        return self.inverse(self.forward(r) * inv_lam)


def _pseudo_inverse(lam: np.ndarray) -> np.ndarray:
    """1/lam with the null (constant) mode set to zero, fixing the pressure's free constant."""
    scale = np.max(np.abs(lam))
    small = np.abs(lam) < 1e-10 * scale
    return np.where(small, 0.0, 1.0 / np.where(small, 1.0, lam))


@dataclasses.dataclass(frozen=True, eq=False)
class PressureSolver:
    """Direct solver of ``L phi = r`` for cell-centred pressure; ``method`` is ``"dense"`` or ``"fft"``."""

    grid: Grid
    method: str
    dtype: object

    def __post_init__(self):
        mats = pressure_line_matrices(self.grid)
        if self.method == "dense":
            diag = FastDiagSolver.from_matrices(mats, self.dtype)
            object.__setattr__(self, "_diag", diag)
            object.__setattr__(self, "_inv", np.asarray(_pseudo_inverse(diag.eigenvalue_sum()), self.dtype))
        elif self.method == "fft":
            if not all(self.grid.periodic(a) for a in range(3)):
                raise ValueError("poisson method 'fft' needs a grid periodic on all axes")
            h = self.grid.spacing
            n = self.grid.shape
            ks = [np.fft.fftfreq(n[0]), np.fft.fftfreq(n[1]), np.fft.rfftfreq(n[2])]
            lam = [(2.0 * np.cos(2.0 * np.pi * k) - 2.0) / (hh * hh) for k, hh in zip(ks, h)]
            lsum = lam[0][:, None, None] + lam[1][None, :, None] + lam[2][None, None, :]
            object.__setattr__(self, "_inv", np.asarray(_pseudo_inverse(lsum), self.dtype))
        else:
            raise ValueError(f"unknown poisson method {self.method!r}")

    def __call__(self, r):
        if self.method == "dense":
            return self._diag.poisson(r, self._inv)
        rh = jnp.fft.rfftn(r)
        return jnp.fft.irfftn(rh * self._inv, s=r.shape).astype(r.dtype)


def default_poisson_method(grid: Grid) -> str:
    """The faster method by benchmark: FFT when every axis is periodic, dense eigenbases otherwise."""
    return "fft" if all(grid.periodic(a) for a in range(3)) else "dense"


def check_bcs_solvable(grid: Grid) -> None:
    """A closed box with inflow but no outflow has no divergence-free solution."""
    if grid.has(INFLOW) and not grid.has(OUTFLOW):
        raise ValueError("an inflow face needs an outflow face somewhere (mass must leave the box)")
