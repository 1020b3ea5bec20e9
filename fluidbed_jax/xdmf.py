"""ParaView/VisIt access to a run: an XDMF (v3) sidecar ``RUN.xmf`` beside ``RUN.h5``.

The run file's arrays are stored with z varying fastest (C order of ``(x, y, z)``); XDMF's
structured meshes take the first-varying index as X. So each field lives on a structured mesh whose
node coordinates are given explicitly (``X_Y_Z`` geometry), which places every value at its true
position — including the staggering: ``u`` on the x-faces, ``v`` on the y-faces, ``w`` on the
z-faces (each its own mesh), ``p`` at cell centres. Spheres are a ``Polyvertex`` set per snapshot
with an explicit connectivity and velocity, spin, force and torque attributes (use ParaView's Glyph
filter with the sphere diameter for a Fig. 2-like view).

The run file stores each quantity as one ``(time, ...)`` dataset. XDMF can address one snapshot of
it only through a ``HyperSlab`` DataItem, which ParaView's Xdmf3 reader skips (it then shows no
values). So the sidecar file ``RUN_mesh.h5`` holds, besides the node coordinates, one HDF5 *virtual*
dataset per quantity and snapshot (``snap/<name>/<i>``) that maps onto that snapshot in the run file:
every reader sees a plain dataset, and the run file is referenced, not copied (the sidecar stays a
few hundred kB). Both ParaView readers (Xdmf3 and the older XDMF reader) open it.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from .io import PARTICLE_VARS, RunFileError

_FIELDS = {"u": ("xf", "y", "z"), "v": ("x", "yf", "z"), "w": ("x", "y", "zf"), "p": ("x", "y", "z")}
_NUMBER = {"f": "Float", "i": "Int", "u": "UInt"}


def _item(path, name, shape, dtype) -> str:
    dtype = np.dtype(dtype)
    d = " ".join(str(x) for x in shape)
    return (f'<DataItem Dimensions="{d}" NumberType="{_NUMBER[dtype.kind]}" Precision="{dtype.itemsize}" '
            f'Format="HDF">{path}:/{name}</DataItem>')


def _snapshot_views(m: h5py.File, run_name: str, name: str, dset: h5py.Dataset) -> None:
    """Virtual datasets ``snap/<name>/<i>``, each mapping one time slice of ``dset``."""
    source = h5py.VirtualSource(run_name, dset.name, shape=dset.shape, dtype=dset.dtype)
    grp = m.require_group(f"snap/{name}")
    for i in range(dset.shape[0]):
        layout = h5py.VirtualLayout(shape=dset.shape[1:], dtype=dset.dtype)
        layout[...] = source[i]
        grp.create_virtual_dataset(str(i), layout)


def write_xdmf(run_path) -> Path:
    """Write ``RUN.xmf`` and its sidecar ``RUN_mesh.h5`` (node coordinates, sphere connectivity and
    per-snapshot virtual views of the run file) for a run file; returns the .xmf path.

    The views name the run file relative to the sidecar, so the pair (and the ``.xmf``) can be moved
    together to another directory or machine.
    """
    run_path = Path(run_path)
    if not run_path.is_file():
        raise RunFileError(f"run file {str(run_path)!r}: not found")
    mesh_path = run_path.with_name(run_path.stem + "_mesh.h5")
    xmf = run_path.with_suffix(".xmf")
    rel_run, rel_mesh = run_path.name, mesh_path.name
    tmp = mesh_path.with_name(mesh_path.name + ".tmp")
    try:
        f = h5py.File(run_path, "r")
    except OSError as exc:
        raise RunFileError(f"run file {str(run_path)!r}: not a readable HDF5 file ({exc})") from None
    with f:
        if "time" not in f or "x" not in f:
            raise RunFileError(f"run file {str(run_path)!r}: not a fluidbed run file (no 'time' or grid coordinates)")
        times = np.asarray(f["time"][...])
        fields = [k for k in _FIELDS if k in f]
        coords = {k: np.asarray(f[k][...]) for k in ("x", "y", "z", "xf", "yf", "zf")}
        dtypes = {k: f[k].dtype for k in fields}
        particles = [k for k in PARTICLE_VARS if k in f]
        n_particles = f["particle_position"].shape[1] if particles else 0
        pdtype = f["particle_position"].dtype if particles else np.dtype(np.float32)
        try:
            with h5py.File(tmp, "w") as m:
                for k in fields:
                    X, Y, Z = np.meshgrid(*[coords[a] for a in _FIELDS[k]], indexing="ij")
                    m.create_dataset(f"{k}_xyz", data=np.stack([X, Y, Z], axis=-1).astype(np.float32).reshape(-1, 3))
                    _snapshot_views(m, rel_run, k, f[k])
                if particles:
                    m.create_dataset("sphere_connectivity", data=np.arange(n_particles, dtype=np.int32))
                    for k in particles:
                        _snapshot_views(m, rel_run, k, f[k])
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, mesh_path)
    out = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
           '<Grid Name="run" GridType="Collection" CollectionType="Temporal">']
    for i, t in enumerate(times):
        out.append(f'<Grid Name="t{i}" GridType="Collection" CollectionType="Spatial"><Time Value="{t:.9g}"/>')
        for k in fields:
            shape = [len(coords[a]) for a in _FIELDS[k]]
            n = int(np.prod(shape))
            out.append(f'<Grid Name="{k}" GridType="Uniform"><Topology TopologyType="3DSMesh" Dimensions="{" ".join(map(str, shape))}"/>')
            out.append(f'<Geometry GeometryType="XYZ">{_item(rel_mesh, f"{k}_xyz", (n, 3), np.float32)}</Geometry>')
            out.append(f'<Attribute Name="{k}" AttributeType="Scalar" Center="Node">'
                       f'{_item(rel_mesh, f"snap/{k}/{i}", shape, dtypes[k])}</Attribute></Grid>')
        if particles:
            out.append(f'<Grid Name="spheres" GridType="Uniform">'
                       f'<Topology TopologyType="Polyvertex" NumberOfElements="{n_particles}" NodesPerElement="1">'
                       f'{_item(rel_mesh, "sphere_connectivity", (n_particles,), np.int32)}</Topology>')
            out.append(f'<Geometry GeometryType="XYZ">{_item(rel_mesh, f"snap/particle_position/{i}", (n_particles, 3), pdtype)}</Geometry>')
            for k in particles[1:]:
                out.append(f'<Attribute Name="{k}" AttributeType="Vector" Center="Node">'
                           f'{_item(rel_mesh, f"snap/{k}/{i}", (n_particles, 3), pdtype)}</Attribute>')
            out.append("</Grid>")
        out.append("</Grid>")
    out += ["</Grid>", "</Domain>", "</Xdmf>"]
    xmf.write_text("\n".join(out) + "\n")
    return xmf
