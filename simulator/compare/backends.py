"""Where episodes run: a local process pool or a Ray cluster. Both take the specs and yield
records as episodes finish (completion order; the sweep sorts them)."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Iterable, Iterator

from simulator.compare.plan import EpisodeSpec, PlanError
from simulator.compare.worker import init_worker, run_spec

RAY_LOCAL_CPUS = 2


class BackendError(RuntimeError):
    """The backend could not run the sweep (workers died, Ray unreachable); finished episodes are kept."""


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _pool_context():
    """forkserver: workers fork from a clean server that imported the simulator once (cheap to
    start, and no fork of a process that runs threads such as the progress bar)."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["simulator.compare.worker", "simulator.plots", "planners.registry"])
        return ctx
    return multiprocessing.get_context("spawn")


def run_local(specs: Iterable[EpisodeSpec], workers: int) -> Iterator[dict]:
    """A process pool of ``workers`` processes, reused for every episode."""
    specs = list(specs)
    if not specs:
        return
    workers = max(1, min(workers, len(specs)))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(), initializer=init_worker,
                               initargs=(os.getpid(),))
    try:
        pending = {pool.submit(run_spec, s) for s in specs}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    yield f.result()
                except BrokenProcessPool as e:
                    raise BackendError(f"a worker process died unexpectedly ({e})") from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def ray_module():
    try:
        import ray
    except ImportError:
        raise PlanError(
            "--backend ray needs Ray, which is an optional extra: pip install 'collector-sim[ray]' "
            "(or use --backend local)"
        ) from None
    return ray


def run_ray(specs: Iterable[EpisodeSpec], address: str | None, workers: int | None) -> Iterator[dict]:
    """The same episodes as Ray tasks. ``address=None`` starts a local Ray with ``workers`` (default
    2) CPUs; otherwise connects (``auto``, ``ray://host:10001``, ``host:6379``). Cluster nodes must
    have collector-sim installed. Ray reuses worker processes, so planners stay cached there too."""
    import logging

    ray = ray_module()
    specs = list(specs)
    started_here = not ray.is_initialized()
    try:
        if started_here:
            opts = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
            if address:
                ray.init(address=address, **opts)
            else:
                ray.init(num_cpus=workers or RAY_LOCAL_CPUS, **opts)
    except Exception as e:
        raise BackendError(f"could not start or reach Ray{f' at {address}' if address else ''}: {e}") from None
    task = ray.remote(num_cpus=1, max_retries=0)(run_spec)
    refs = []
    try:
        refs = [task.remote(s) for s in specs]
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    yield ray.get(ref)
                except Exception as e:  # run_spec catches planner errors; this is Ray itself
                    raise BackendError(f"a Ray task failed: {e}") from None
    finally:
        for ref in refs:
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
        if started_here:
            ray.shutdown()
