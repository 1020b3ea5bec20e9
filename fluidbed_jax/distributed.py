"""Runs over several processes: JAX's multi-process runtime (:mod:`jax.distributed`), one process
per host (or per GPU), every process running the same program on its part of one device mesh.

* ``run.processes = N`` (``fluidbed run``) starts N local processes on this machine
  (:func:`launch_local`): for tests, and for a host with several GPUs. Each child is
  ``fluidbed run ... --coordinator HOST:PORT --process-id I``.
* On a cluster, ``fluidbed run CONFIG --distributed`` is started once per host (``srun``,
  ``mpirun``): :func:`jax.distributed.initialize` reads the launcher's environment.

``run.devices`` counts the devices of one process; the mesh spans all processes' devices, the gas
fields are split into slabs over it exactly as on one process (:mod:`fluidbed_jax.sharding`), and
the sphere state is replicated (each device's immersed boundary works on its own spheres). On CPU
the processes exchange through Gloo (``jax_cpu_collectives_implementation``). Each process writes its own slabs
(:mod:`fluidbed_jax.parts`); process 0 writes everything that is replicated.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import jax

# how long a process waits for the others to join (s)
JOIN_TIMEOUT_S = 120
# after one local process failed, how long the others get to end by themselves before they are killed
# (a process waiting in a collective for the failed one would wait for ever)
GRACE_S = 20.0


def initialize(coordinator: str | None = None, processes: int | None = None, process_id: int | None = None) -> None:
    """Join the run's processes (all ``None``: from a cluster launcher's environment).

    Must come before any JAX computation. On CPU, collectives go through Gloo."""
    if os.environ.get("JAX_PLATFORMS", "").split(",")[0] in ("", "cpu"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if coordinator is None:
        jax.distributed.initialize(initialization_timeout=JOIN_TIMEOUT_S)
    else:
        jax.distributed.initialize(coordinator, num_processes=processes, process_id=process_id,
                                   initialization_timeout=JOIN_TIMEOUT_S)


def process_count() -> int:
    return jax.process_count()


def process_index() -> int:
    return jax.process_index()


def is_main() -> bool:
    """Whether this is process 0, which writes what every process holds alike."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Wait until every process reaches the barrier ``name`` (nothing to wait for on one process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_local(argv: list[str], processes: int, timeout_s: float | None = None, env: dict | None = None,
                 quiet: tuple[str, ...] = ("--no-progress",), joined: bool = True) -> int:
    """Run ``fluidbed <argv>`` as ``processes`` local processes joined through a coordinator on a
    free port (``joined = False``: independent processes, each told ``--share I/N``); returns the
    exit status of the first process that failed, else 0.

    Process 0's output is this process's; the others print errors only (``quiet``: the options that
    turn their progress off; no warnings).
    When one process fails, the others get :data:`GRACE_S` to end before they are killed, and the
    whole launch is killed after ``timeout_s`` (a hung collective): status 124."""
    port = free_port()
    base = dict(os.environ if env is None else env)
    procs = []
    for i in range(processes):
        args = [sys.executable, "-m", "fluidbed_jax.cli", *argv]
        args += (["--coordinator", f"127.0.0.1:{port}", "--process-id", str(i), "--num-processes", str(processes)]
                 if joined else ["--share", f"{i}/{processes}"])
        penv = dict(base)
        if i > 0:
            args.extend(quiet)
            penv["PYTHONWARNINGS"] = "ignore"
        procs.append(subprocess.Popen(args, env=penv, stdout=None if i == 0 else subprocess.DEVNULL))
    t0, failed_at, first = time.monotonic(), None, 0
    try:
        while any(p.poll() is None for p in procs):
            codes = [p.poll() for p in procs]
            if failed_at is None and any(c not in (None, 0) for c in codes):
                failed_at, first = time.monotonic(), next(c for c in codes if c not in (None, 0))
            late = failed_at is not None and time.monotonic() - failed_at > GRACE_S
            if late or (timeout_s is not None and time.monotonic() - t0 > timeout_s):
                for p in procs:
                    if p.poll() is None:
                        p.kill()
                if not late:
                    print(f"error: the {processes} processes did not finish within {timeout_s:g} s: killed",
                          file=sys.stderr)
                    return 124
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    codes = [p.wait() for p in procs]
    return first or next((c for c in codes if c != 0), 0)


def exit_now(code: int) -> None:
    """End a process of a joined run at once with ``code`` (after a failure): a normal exit would
    wait for the other processes at JAX's shutdown barrier, and they may be waiting for this one."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
