"""Run a sweep's jobs: logged subprocesses, in a bounded local pool or as Ray tasks.

A job is a command line, a working directory and a log file; its outcome is the exit
status, so a crashing run fails alone and the sweep goes on. With Ray each job is one
task that runs the *same* subprocess on whichever node Ray picks: the working
directory and the run folders must be on a filesystem all nodes share, and fixrl
must be importable there (this module holds the task's function).
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

# environment a job needs wherever it runs (Ray workers on other nodes do not share
# the driver's environment): the autoencoder cache, headless rendering, imports
FORWARDED_PREFIXES = ("FIXRL_", "MUJOCO_", "WANDB_", "PYOPENGL_")
FORWARDED_NAMES = ("PYTHONPATH",)


@dataclass(frozen=True)
class Job:
    """One logged command: ``command`` run in ``cwd``, output appended to ``log``."""

    name: str
    command: tuple[str, ...]
    cwd: str
    log: str
    env: dict[str, str] = field(default_factory=dict)


def forwarded_env(threads: int) -> dict[str, str]:
    """The driver's variables a job needs, and ``threads`` for OpenMP/MKL."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k.startswith(FORWARDED_PREFIXES) or k in FORWARDED_NAMES
    }
    env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return env


def run_job(job: Job) -> dict:
    """Run one job to its end; returns name, exit status, seconds and host."""
    start = time.time()
    with open(job.log, "a") as log:
        log.write(
            f"\n$ {' '.join(job.command)}   (cwd {job.cwd}, "
            f"host {socket.gethostname()})\n"
        )
        log.flush()
        proc = subprocess.run(
            list(job.command),
            cwd=job.cwd,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **job.env},
            check=False,
        )
    return {
        "name": job.name,
        "returncode": proc.returncode,
        "seconds": time.time() - start,
        "host": socket.gethostname(),
    }


def run_local(
    jobs: Sequence[Job], workers: int, on_done: Callable[[dict], None] = print
) -> list[dict]:
    """At most ``workers`` jobs at once, each in its own process."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for future in as_completed([pool.submit(run_job, job) for job in jobs]):
            results.append(future.result())
            on_done(results[-1])
    return results


def run_ray(
    jobs: Sequence[Job],
    address: str,
    cpus_per_job: int,
    *,
    local_cpus: int | None = None,
    on_done: Callable[[dict], None] = print,
) -> list[dict]:
    """Each job as a Ray task; ``address='local'`` starts (and stops) a local Ray.

    An already initialised Ray (``ray.init`` called by the caller) is used as is.
    """
    import ray

    started = not ray.is_initialized()
    if started:
        local = address == "local"
        ray.init(
            address=None if local else address,
            include_dashboard=False,
            num_cpus=local_cpus if local else None,
            log_to_driver=False,
        )
    try:
        task = ray.remote(num_cpus=cpus_per_job, max_retries=0)(run_job)
        pending = {task.remote(job): job for job in jobs}
        results = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(done[0])
            try:
                results.append(ray.get(done[0]))
            except ray.exceptions.RayError as err:  # the task itself died, not the run
                results.append(
                    {"name": job.name, "returncode": None, "error": str(err)}
                )
            on_done(results[-1])
        return results
    finally:
        if started:
            ray.shutdown()
