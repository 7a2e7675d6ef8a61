"""One executor for independent jobs: the twin's shards, Table I over seeds, the sensitivity map.

:func:`run_jobs` runs ``fn(*args)`` for every ``args`` of ``jobs`` and yields ``(job index,
result)`` as jobs finish (any order), with the same knobs everywhere:

- ``backend``: ``"process"`` (a ``spawn`` process pool; one worker runs the jobs in this
  process, in order) or ``"ray"`` (Ray tasks, one CPU each; ``pip install 'poe[ray]'``, imported
  only when asked for);
- ``workers``: parallel jobs (``None``: all cores), never more than there are jobs;
- ``threads``: BLAS / OpenMP threads of every worker process (``OMP_NUM_THREADS`` and the like
  set while the pool starts; ``None``: inherited);
- ``in_flight``: jobs submitted at a time (``None``: all), so finished ones are consumed promptly.

>>> sorted(run_jobs(pow, [(2, 3), (3, 2)], workers=1))
[(0, 8), (1, 9)]
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["BACKENDS", "THREAD_VARS", "limited_threads", "process_pool", "run_jobs", "worker_count"]

#: The executors :func:`run_jobs` knows.
BACKENDS = ("process", "ray")
#: Environment variables that set the thread count of BLAS / OpenMP libraries in child processes.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS")


def worker_count(workers: int | None, n_jobs: int) -> int:
    """Parallel workers for ``n_jobs`` jobs: ``workers`` (``None``: all cores), at least 1, at most ``n_jobs``."""
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise ValueError(f"workers: expected an int >= 1 or None, got {workers!r}")
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    return max(1, min(n, max(1, int(n_jobs))))


@contextlib.contextmanager
def limited_threads(threads: int | None):
    """Set :data:`THREAD_VARS` to ``threads`` for processes started inside the block (restored after)."""
    if threads is None:
        yield
        return
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    for k in THREAD_VARS:
        os.environ[k] = str(int(threads))
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _ray_jobs(fn, jobs, workers: int, purpose: str):
    from ._optional import require_package

    ray = require_package("ray", extra="ray", purpose=purpose)
    if not ray.is_initialized():
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(fn)
    pending = {remote.remote(*a): k for k, a in enumerate(jobs)}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            yield pending.pop(ref), ray.get(ref)


@contextlib.contextmanager
def process_pool(workers: int, threads: int | None = None):
    """A ``spawn`` process pool of ``workers`` processes (BLAS / OpenMP threads as in :func:`run_jobs`),
    for callers that submit jobs and go on with their own work (``pool.submit(fn, *args)``)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with limited_threads(threads), ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        yield pool


def _process_jobs(fn, jobs, workers: int, threads: int | None, in_flight: int | None):
    from concurrent.futures import FIRST_COMPLETED, wait

    limit = len(jobs) if in_flight is None else max(1, int(in_flight))
    queue = list(enumerate(jobs))
    with process_pool(workers, threads) as pool:
        futures = {}
        while queue or futures:
            while queue and len(futures) < limit:
                k, a = queue.pop(0)
                futures[pool.submit(fn, *a)] = k
            done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for fut in done:
                yield futures.pop(fut), fut.result()


def run_jobs(fn: Callable[..., Any], jobs: Sequence[tuple], *, backend: str = "process", workers: int | None = None,
             threads: int | None = None, in_flight: int | None = None,
             purpose: str = "running jobs on a Ray cluster") -> Iterator[tuple[int, Any]]:
    """Run ``fn(*jobs[k])`` for every ``k``; yield ``(k, result)`` as jobs finish.

    Parameters
    ----------
    fn : callable
        A module-level function (picklable: it runs in worker processes).
    jobs : sequence of tuple
        The positional arguments of each call.
    backend : {"process", "ray"}
    workers : int or None
        Parallel jobs (``None``: all cores; at most ``len(jobs)``). One worker (process backend)
        runs every job here, in order.
    threads : int or None
        BLAS / OpenMP threads of each worker process (process backend).
    in_flight : int or None
        Jobs submitted to the pool at a time (process backend; ``None``: all at once).
    purpose : str
        Named in the message when Ray is asked for but not installed.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    jobs = [tuple(a) for a in jobs]
    if not jobs:
        return
    n = worker_count(workers, len(jobs))
    if backend == "ray":
        yield from _ray_jobs(fn, jobs, n, purpose)
    elif n == 1:
        for k, a in enumerate(jobs):
            yield k, fn(*a)
    else:
        yield from _process_jobs(fn, jobs, n, threads, in_flight)
