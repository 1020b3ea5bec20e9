"""Staggered (MAC) grid with one boundary condition per face.

Conventions
-----------
* Axes 0, 1, 2 are x, y, z; z is vertical (gravity along -z, inflow at the bottom in beds).
* Cell ``i`` along an axis spans ``[i h, (i + 1) h]``; its centre is at ``(i + 1/2) h``.
* Velocity component ``c`` lives on the faces normal to axis ``c``. Face ``i`` sits at ``i h``,
  between cells ``i - 1`` and ``i``. Along a periodic axis there are ``N`` faces (face ``N`` is
  face ``0``); along a bounded axis there are ``N + 1`` faces, the two boundary faces included.
  Along the two other axes the component is cell-centred.
* Pressure is cell-centred, shape ``(nx, ny, nz)``.

Boundary kinds (per face)
-------------------------
``periodic``  both faces of an axis, or neither.
``wall``      no-slip, no-penetration.
``inflow``    prescribed normal velocity into the domain (uniform, the ``inflow_velocity``
              parameter), zero tangential velocity: the distributor plate of a bed.
``outflow``   constant pressure (p = 0) and zero normal gradient of velocity.

The grid is static (hashable): it fixes shapes and code paths at trace time.
"""

from __future__ import annotations

import dataclasses

import numpy as np

PERIODIC = "periodic"
WALL = "wall"
INFLOW = "inflow"
OUTFLOW = "outflow"
BC_KINDS = (PERIODIC, WALL, INFLOW, OUTFLOW)



@dataclasses.dataclass(frozen=True)
class BoundaryKind:
    """What one boundary kind means to each part of the code: the one table they all read.

    Attributes:
        name: the kind, as written in configs.
        pressure_end: end condition of the pressure Poisson operator along the face's axis:
            ``"neumann"`` (no flux through the face) or ``"dirichlet_face"`` (p = 0 on the face).
        tangential_end: end condition of the viscous operator for the velocity tangential to the
            face: ``"dirichlet_face"`` (no slip) or ``"neumann"`` (zero normal gradient).
        tangential_mirror: sign of the ghost image of a tangential velocity (and of any
            cell-centred vector component) about the face: -1 no slip, +1 zero gradient.
        scalar_mirror: sign of the ghost image of a cell-centred scalar (pressure) about the face:
            +1 zero gradient, -1 zero value.
        normal_prescribed: the face's own normal velocity is set by the condition (0 at a wall,
            the inflow velocity at the distributor); ghost faces mirror ``2 u_b - u_k``. False:
            the normal velocity is extrapolated (ghost ``u_k``).
        particle_face: what a sphere meets there: ``"wall"`` (a contact plane), ``"open"`` (it
            leaves the domain) or ``"periodic"``.
    """

    name: str
    pressure_end: str
    tangential_end: str
    tangential_mirror: float
    scalar_mirror: float
    normal_prescribed: bool
    particle_face: str


BOUNDARY_KINDS = {
    PERIODIC: BoundaryKind(PERIODIC, "periodic", "periodic", 1.0, 1.0, False, "periodic"),
    WALL: BoundaryKind(WALL, "neumann", "dirichlet_face", -1.0, 1.0, True, "wall"),
    INFLOW: BoundaryKind(INFLOW, "neumann", "dirichlet_face", -1.0, 1.0, True, "wall"),
    OUTFLOW: BoundaryKind(OUTFLOW, "dirichlet_face", "neumann", 1.0, -1.0, False, "open"),
}


def boundary(kind: str) -> BoundaryKind:
    """The :class:`BoundaryKind` of a kind name (``ValueError`` naming the allowed kinds)."""
    try:
        return BOUNDARY_KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown boundary kind {kind!r}; allowed: {', '.join(BC_KINDS)}") from None


AXES = ("x", "y", "z")
FACE_NAMES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")


@dataclasses.dataclass(frozen=True)
class Grid:
    """Uniform staggered grid.

    Args:
        shape: number of cells ``(nx, ny, nz)``.
        size: domain lengths ``(Lx, Ly, Lz)`` in m.
        bc: per axis a pair ``(lo, hi)`` of boundary kinds.
    """

    shape: tuple[int, int, int]
    size: tuple[float, float, float]
    bc: tuple[tuple[str, str], tuple[str, str], tuple[str, str]]

    def __post_init__(self):
        for a in range(3):
            lo, hi = self.bc[a]
            if (lo == PERIODIC) != (hi == PERIODIC):
                raise ValueError(f"axis {AXES[a]}: periodic must be set on both faces or neither")

    @property
    def spacing(self) -> tuple[float, float, float]:
        return tuple(L / n for L, n in zip(self.size, self.shape))

    @property
    def cell_volume(self) -> float:
        h = self.spacing
        return h[0] * h[1] * h[2]

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    def periodic(self, axis: int) -> bool:
        return self.bc[axis][0] == PERIODIC

    def n_faces(self, axis: int) -> int:
        n = self.shape[axis]
        return n if self.periodic(axis) else n + 1

    def component_shape(self, c: int) -> tuple[int, int, int]:
        """Array shape of velocity component ``c`` (boundary faces included)."""
        s = list(self.shape)
        s[c] = self.n_faces(c)
        return tuple(s)

    def centres(self, axis: int) -> np.ndarray:
        h = self.spacing[axis]
        return (np.arange(self.shape[axis]) + 0.5) * h

    def faces(self, axis: int) -> np.ndarray:
        h = self.spacing[axis]
        return np.arange(self.n_faces(axis)) * h

    def component_coords(self, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """1-D coordinates of the points of component ``c`` along x, y, z."""
        return tuple(self.faces(a) if a == c else self.centres(a) for a in range(3))

    def face_kinds(self) -> dict[str, str]:
        return {FACE_NAMES[2 * a + s]: self.bc[a][s] for a in range(3) for s in range(2)}

    def has(self, kind: str) -> bool:
        return any(kind in pair for pair in self.bc)


def dct_fft_applicable(grid: Grid) -> str | None:
    """``None`` if ``"dct-fft"`` applies to ``grid``, else the reason it does not."""
    lo, hi = grid.bc[2]
    ends = {lo, hi}
    if OUTFLOW not in ends or not ends - {OUTFLOW} <= {WALL, INFLOW} or len(ends) != 2:
        return f"z faces ({lo}, {hi}): needs an outflow face at one end of z and a wall or inflow face at the other"
    if grid.shape[2] % 2:
        return f"{grid.shape[2]} cells along z: needs an even number"
    return None
