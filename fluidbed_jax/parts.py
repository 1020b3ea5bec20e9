"""Run files written by several processes: each process writes its own slabs of the gas fields into
its own part file, and the run file presents them as one dataset through HDF5 virtual datasets.

A run of N processes writing ``RUN.h5`` (process 0 writes the run file itself: coordinates,
diagnostics, particles, the replicated part of the checkpoint) has part files
``RUN.s<K>.p<I>.h5`` beside it, one per process ``I`` and *segment* ``K`` (a run or restart: a
restart starts a new segment, so it may change the process count). A part file holds

* ``u, v, w, p`` of shape ``(time, <the process's block>)``: the slab of the split axis
  (``run.shard_axis``) the process owns, along a 1-D even split of that axis;
* groups ``checkpoint0`` and ``checkpoint1``: the split fields of the state (velocities, pressure,
  tendencies) written in turn, so that a run killed while writing one keeps the other whole; the run
  file's checkpoint names the slot that is complete (attr ``parts``).

In the run file, ``u, v, w, p`` are virtual datasets mapping every segment's snapshots, so xarray,
:func:`fluidbed_jax.io.open_run`, ``fluidbed analyze`` and ``fluidbed xdmf`` read them as in a run
of one process (same variables, dims and attrs). The mapping is rebuilt, at its exact extent, after
every snapshot (it holds only metadata). The layout is JSON: the split axis, the fields' shapes and dims, and each segment's first snapshot, count, process
count and blocks (attr ``layout`` of the group ``parts``). A run file of one process that is
restarted on several keeps its fields in ``parts/segment0`` inside itself (segment 0 of the mapping). Part file names are relative to the run
file: keep the files together.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
from h5py import h5d, h5p, h5s, h5t

SNAPSHOT_FIELDS = ("u", "v", "w", "p")
# the state's split fields (stable checkpoint names): in the part files' checkpoint slots
CHECKPOINT_FIELDS = ("u", "v", "w", "p", "tendency_u", "tendency_v", "tendency_w")
LAYOUT_GROUP, LAYOUT_ATTR = "parts", "layout"  # the layout: an attr of a group (xarray shows the root's attrs only)
SELF = "."  # a virtual source in the run file itself
LEGACY = "parts/segment0"  # where a one-process run file's fields go when several processes continue it
_SCALE_ATTRS = ("DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME", "_Netcdf4Dimid", "_Netcdf4Coordinates")


def part_path(path, segment: int, rank: int) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}.s{segment}.p{rank}{path.suffix}")


def even_blocks(n: int, processes: int) -> list[list[int]]:
    """``[lo, hi)`` of each process along an axis of ``n`` points (ceil-sized, the last shorter)."""
    w = -(-n // processes)
    return [[min(n, i * w), min(n, (i + 1) * w)] for i in range(processes)]


def local_block(arr, lo: int, hi: int, axis: int) -> np.ndarray:
    """Points ``[lo, hi)`` along ``axis`` of ``arr`` from what this process holds of it (its
    addressable shards of a global array; a host array whole). Raises if it holds less."""
    if not hasattr(arr, "addressable_shards"):
        return np.asarray(np.take(np.asarray(arr), np.arange(lo, hi), axis=axis))
    shape = list(arr.shape)
    shape[axis] = hi - lo
    out = np.empty(shape, arr.dtype)
    have = np.zeros(hi - lo, bool)
    for sh in arr.addressable_shards:
        sl = sh.index[axis] if len(sh.index) > axis else slice(None)
        a, b = sl.start or 0, arr.shape[axis] if sl.stop is None else sl.stop
        a2, b2 = max(a, lo), min(b, hi)
        if a2 >= b2 or have[a2 - lo:b2 - lo].all():
            continue
        data = np.asarray(sh.data)
        take = [slice(None)] * arr.ndim
        take[axis] = slice(a2 - a, b2 - a)
        put = [slice(None)] * arr.ndim
        put[axis] = slice(a2 - lo, b2 - lo)
        out[tuple(put)] = data[tuple(take)]
        have[a2 - lo:b2 - lo] = True
    if not have.all():
        raise RuntimeError(f"process holds {int(have.sum())} of the {hi - lo} points [{lo}, {hi}) it writes")
    return out


def read_layout(h: h5py.File) -> dict | None:
    if LAYOUT_GROUP not in h:
        return None
    return json.loads(h[LAYOUT_GROUP].attrs[LAYOUT_ATTR])


def _write_layout(h: h5py.File, layout: dict) -> None:
    h.require_group(LAYOUT_GROUP).attrs[LAYOUT_ATTR] = json.dumps(layout)


def is_parts_file(path) -> bool:
    with h5py.File(path, "r", locking=False) as h:
        return LAYOUT_GROUP in h


def _detach_and_delete(h: h5py.File, name: str) -> None:
    d = h[name]
    for i in range(d.ndim):
        for scale in list(d.dims[i].values()):
            d.dims[i].detach_scale(scale)
    del h[name]


def _field_meta(d: h5py.Dataset) -> dict:
    return {"shape": list(d.shape[1:]), "dims": [s.name.lstrip("/") for dim in d.dims for s in dim.values()][: d.ndim],
            "dtype": d.dtype.str, "attrs": {k: (v.decode() if isinstance(v, bytes) else str(v)) for k, v in d.attrs.items()
                                            if k not in _SCALE_ATTRS}}


def _map(dcpl, total: tuple, first: int, count: int, lo: int, hi: int, axis: int, source: str, dataset: str):
    """Map ``count`` snapshots of the block ``[lo, hi)`` along field ``axis`` from ``source:dataset``."""
    shape = list(total[1:])
    width = list(shape)
    width[axis] = hi - lo
    vs = h5s.create_simple(total, total)
    start = [first] + [0] * len(shape)
    start[1 + axis] = lo
    vs.select_hyperslab(tuple(start), (count,) + (1,) * len(shape), None, (1,) + tuple(width))
    ss = h5s.create_simple((count,) + tuple(width), (h5s.UNLIMITED,) + tuple(width))
    ss.select_hyperslab((0,) * (1 + len(shape)), (count,) + (1,) * len(shape), None, (1,) + tuple(width))
    dcpl.set_virtual(vs, source.encode(), dataset.encode(), ss)


def rebuild(h: h5py.File, path, layout: dict) -> None:
    """(Re)create the run file's virtual ``u, v, w, p`` over every segment at the layout's counts."""
    total_t = sum(seg["count"] for seg in layout["segments"])
    axis = layout["axis"]
    for name, meta in layout["fields"].items():
        if name in h:
            _detach_and_delete(h, name)
        total = (total_t,) + tuple(meta["shape"])
        dcpl = h5p.create(h5p.DATASET_CREATE)
        dt = np.dtype(meta["dtype"])
        dcpl.set_fill_value(np.array(np.nan, dt))
        for k, seg in enumerate(layout["segments"]):
            if seg["count"] == 0:
                continue
            for rank, (lo, hi) in enumerate(seg["blocks"][name]):
                if hi <= lo:
                    continue
                if seg.get("source") == SELF:
                    src, dset = SELF, f"{LEGACY}/{name}"
                else:
                    src, dset = part_path(path, k, rank).name, name
                _map(dcpl, total, seg["first"], seg["count"], lo, hi, axis, src, dset)
        space = h5s.create_simple(total, total)
        d = h5py.Dataset(h5d.create(h.id, name.encode(), h5t.py_create(dt), space, dcpl=dcpl))
        for i, dim in enumerate(meta["dims"]):
            d.dims[i].attach_scale(h[dim])
        for k, v in meta["attrs"].items():
            d.attrs[k] = v


def begin_segment(path, processes: int, axis: int) -> int:
    """Start a segment of ``processes`` processes in the run file ``path`` (process 0 only): its
    first snapshot is the file's next one. A file of one process moves its fields into
    ``parts/segment0`` (the first segment, read from the run file itself); the last segment ends at the
    file's snapshot count (records a restart dropped stay unmapped). Returns the segment's index."""
    with h5py.File(path, "a") as h:
        n = int(h["time"].shape[0])
        layout = read_layout(h)
        if layout is None:
            layout = {"axis": axis, "fields": {}, "segments": []}
            fields = [f for f in SNAPSHOT_FIELDS if f in h]
            layout["fields"] = {f: _field_meta(h[f]) for f in fields}
            if n > 0 and fields:
                h.create_group(LEGACY)
                for f in fields:
                    d = h[f]
                    if d.shape[0] > n:
                        d.resize(n, axis=0)
                    h.move(f, f"{LEGACY}/{f}")
                layout["segments"].append({"first": 0, "count": n, "processes": 1, "source": SELF,
                                           "blocks": {f: [[0, layout["fields"][f]["shape"][axis]]] for f in fields}})
        _keep_first(layout, n)  # a restart dropped records: the segments end at the file's count
        layout["axis"] = axis
        layout["segments"].append({"first": n, "count": 0, "processes": processes,
                                   "blocks": {f: even_blocks(m["shape"][axis], processes) for f, m in layout["fields"].items()}})
        _write_layout(h, layout)
        rebuild(h, path, layout)
        return len(layout["segments"]) - 1


def segment_count(path) -> int:
    with h5py.File(path, "r", locking=False) as h:
        return len(read_layout(h)["segments"])


def segment_layout(path, segment: int) -> dict:
    with h5py.File(path, "r", locking=False) as h:
        layout = read_layout(h)
    return {"axis": layout["axis"], "fields": layout["fields"], **layout["segments"][segment]}


def create_part(path, segment: int, rank: int, seg: dict) -> None:
    """This process's part file of ``segment``: empty, extendable ``u, v, w, p`` of its blocks."""
    axis = seg["axis"]
    with h5py.File(part_path(path, segment, rank), "w") as h:
        for name, meta in seg["fields"].items():
            lo, hi = seg["blocks"][name][rank]
            width = list(meta["shape"])
            width[axis] = hi - lo
            h.create_dataset(name, shape=(0, *width), maxshape=(None, *width), dtype=np.dtype(meta["dtype"]),
                             chunks=(1, *[max(1, w) for w in width]))


def append_part_snapshot(path, segment: int, rank: int, seg: dict, fields: dict) -> None:
    """Append this process's blocks of the snapshot ``fields`` (``name -> array``) to its part file."""
    axis = seg["axis"]
    with h5py.File(part_path(path, segment, rank), "a") as h:
        for name, arr in fields.items():
            lo, hi = seg["blocks"][name][rank]
            d = h[name]
            n = d.shape[0]
            d.resize(n + 1, axis=0)
            if hi > lo:
                d[n] = local_block(arr, lo, hi, axis)


def append_main_snapshot(path, time: float, step: int, particles: dict) -> None:
    """Process 0, after every process appended its blocks: the snapshot's time, step and particles
    in the run file, and the virtual fields extended over it."""
    with h5py.File(path, "a") as h:
        n = int(h["time"].shape[0])
        for name, value in (("time", time), ("step", step), *particles.items()):
            if name in h:
                d = h[name]
                d.resize(n + 1, axis=0)
                d[n] = np.asarray(value)
        layout = read_layout(h)
        layout["segments"][-1]["count"] += 1
        _write_layout(h, layout)
        rebuild(h, path, layout)


def _keep_first(layout: dict, keep: int) -> None:
    """Shorten the layout's segments, the last first, so that they map ``keep`` snapshots at most."""
    used = sum(seg["count"] for seg in layout["segments"])
    for seg in reversed(layout["segments"]):
        cut = min(seg["count"], max(0, used - keep))
        seg["count"] -= cut
        used -= cut


def drop_snapshots_after(path, keep: int) -> None:
    """Keep the first ``keep`` snapshots of a parts run file (its own snapshot records and the
    mapping; the part files keep their data, unmapped)."""
    with h5py.File(path, "a") as h:
        for name in h:
            d = h[name]
            if isinstance(d, h5py.Dataset) and not d.is_virtual and d.ndim and d.dims[0] and "time" in [
                    s.name.lstrip("/") for s in d.dims[0].values()] and d.shape[0] > keep:
                d.resize(keep, axis=0)
        layout = read_layout(h)
        _keep_first(layout, keep)
        _write_layout(h, layout)
        rebuild(h, path, layout)


def write_part_checkpoint(path, segment: int, rank: int, slot: int, seg: dict, arrays: dict) -> dict:
    """This process's blocks of the split checkpoint fields into slot ``slot`` of its part file;
    returns what the run file's checkpoint records of them (``parts`` attr)."""
    axis = seg["axis"]
    procs = seg["processes"]
    record = {"segment": segment, "slot": slot, "axis": axis, "processes": procs, "fields": {}}
    with h5py.File(part_path(path, segment, rank), "a") as h:
        g = h.require_group(f"checkpoint{slot}")
        for name, arr in arrays.items():
            blocks = even_blocks(arr.shape[axis], procs)
            lo, hi = blocks[rank]
            block = local_block(arr, lo, hi, axis)
            if name in g and g[name].shape != block.shape:
                del g[name]
            if name not in g:
                g.create_dataset(name, shape=block.shape, dtype=block.dtype)
            g[name][...] = block
            record["fields"][name] = {"shape": list(arr.shape), "dtype": np.dtype(arr.dtype).str, "blocks": blocks}
    return record


def read_part_checkpoint(path, record: dict) -> dict:
    """The split checkpoint fields of the slot ``record`` names, assembled whole from the parts."""
    out = {}
    axis, k, slot = record["axis"], record["segment"], record["slot"]
    for name, meta in record["fields"].items():
        arr = np.empty(meta["shape"], np.dtype(meta["dtype"]))
        for rank, (lo, hi) in enumerate(meta["blocks"]):
            if hi <= lo:
                continue
            with h5py.File(part_path(path, k, rank), "r", locking=False) as h:
                put = [slice(None)] * arr.ndim
                put[axis] = slice(lo, hi)
                arr[tuple(put)] = h[f"checkpoint{slot}/{name}"][...]
        out[name] = arr
    return out


def part_files(path) -> list[Path]:
    """Every part file a parts run file maps or checkpoints from."""
    with h5py.File(path, "r", locking=False) as h:
        layout = read_layout(h)
    if layout is None:
        return []
    return [part_path(path, k, r) for k, seg in enumerate(layout["segments"]) if seg.get("source") != SELF
            for r in range(seg["processes"]) if part_path(path, k, r).exists()]
