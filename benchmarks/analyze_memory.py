"""Peak memory of ``fluidbed analyze`` against the size of the run file it reads.

``make`` writes a synthetic run file with the run schema of the paper's bed at d/10
(``configs/paper_bed.toml``: 148 x 56 x 420 cells, 2000 spheres, float32, 56 MB of fields per
snapshot) until it holds ``--gb`` GB: smooth random fields, spheres on a jittered lattice in the
lower half of the box, forces near their weight, and the bed diagnostics. ``measure`` runs
``fluidbed analyze`` on it in a child process and reports the child's peak resident memory
(``ru_maxrss``) and wall time. The analysis reads one snapshot at a time, so its peak should not
grow with the number of snapshots.

    python benchmarks/analyze_memory.py make runs/synthetic_1gb.h5 --gb 1
    python benchmarks/analyze_memory.py make runs/synthetic_4gb.h5 --gb 4
    python benchmarks/analyze_memory.py measure runs/synthetic_1gb.h5 runs/synthetic_4gb.h5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make(path: Path, gb: float, seed: int = 0) -> None:
    from fluidbed_jax import io
    from fluidbed_jax.config import load_config
    from fluidbed_jax.grid import Grid
    from fluidbed_jax.models.diagnostics import names
    from fluidbed_jax.models import model_for_config

    cfg = load_config(ROOT / "configs" / "paper_bed.toml")
    grid = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    diag = names(model_for_config(cfg).diagnostic_groups)
    n, d = cfg.particles.count, cfg.particles.diameter
    if path.exists():
        path.unlink()
    io.create_run_file(path, grid, cfg.to_dict(), np.float32, diag, fluid=True, n_particles=n)
    rng = np.random.default_rng(seed)
    L = np.asarray(cfg.domain.size)
    per = [int(L[0] // d) - 1, int(L[1] // d) - 1]
    lattice = np.stack(np.meshgrid(*(np.arange(k) for k in per), np.arange(-(-n // (per[0] * per[1]))), indexing="ij"), -1)
    base = (lattice.reshape(-1, 3)[:n] + 1.0) * d * 1.02
    weight = cfg.particles.density * np.pi / 6 * d**3 * 9.81
    k, t = 0, 0.0
    while path.stat().st_size < gb * 1e9:
        fields = [0.5 + 0.1 * rng.standard_normal(grid.component_shape(c)).astype(np.float32) for c in range(3)]
        p = rng.standard_normal(grid.shape).astype(np.float32)
        pos = base + rng.uniform(-0.01, 0.01, base.shape) * d
        particles = {"particle_position": pos, "particle_velocity": 0.05 * rng.standard_normal((n, 3)),
                     "particle_spin": rng.standard_normal((n, 3)),
                     "particle_force": np.column_stack([0.1 * weight * rng.standard_normal((n, 2)), weight * (1 + 0.2 * rng.standard_normal(n))]),
                     "particle_torque": 1e-9 * rng.standard_normal((n, 3))}
        step = k * 2000
        io.append_snapshot(path, t, step, fields, p, particles=particles)
        io.append_diagnostics(path, t, step, {name: float(rng.uniform(0.02, 0.03)) if "height" in name else float(rng.uniform(0.4, 0.6))
                                              for name in diag})
        k, t = k + 1, t + 0.02
    print(json.dumps({"file": str(path), "snapshots": k, "bytes": path.stat().st_size}))


def measure(path: Path) -> dict:
    """``fluidbed analyze`` on ``path`` in a child: its peak resident memory (MB) and wall time (s)."""
    out = path.with_name(path.stem + "_analysis.nc")
    out.unlink(missing_ok=True)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", "import sys; from fluidbed_jax.cli import main; sys.exit(main(sys.argv[1:]))",
                        "analyze", str(path), "--t-start", "0.01", "--out", str(out), "--overwrite", "--json"],
                       capture_output=True, text=True, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # the largest child so far: one file per process
    if p.returncode != 0:
        raise SystemExit(p.stderr[-2000:])
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    return {"file": str(path), "bytes": path.stat().st_size, "snapshots": summary.get("snapshots"),
            "peak_rss_mb": peak / 1024, "wall_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("file", type=Path)
    m.add_argument("--gb", type=float, required=True)
    r = sub.add_parser("measure")
    r.add_argument("files", type=Path, nargs="+")
    args = ap.parse_args(argv)
    if args.cmd == "make":
        make(args.file, args.gb)
        return 0
    rows = []
    for f in args.files:  # each in a fresh process, so that ru_maxrss is that analysis's own peak
        p = subprocess.run([sys.executable, __file__, "_one", str(f)], capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr[-2000:], file=sys.stderr)
            return 1
        rows.append(json.loads(p.stdout))
        print(json.dumps(rows[-1]), flush=True)
    if len(rows) > 1:
        print(json.dumps({"peak_ratio_last_over_first": rows[-1]["peak_rss_mb"] / rows[0]["peak_rss_mb"],
                          "bytes_ratio": rows[-1]["bytes"] / rows[0]["bytes"]}))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "_one":
        print(json.dumps(measure(Path(sys.argv[2]))))
        sys.exit(0)
    sys.exit(main())
