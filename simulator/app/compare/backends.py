"""Where episodes run: a local process pool or a Ray cluster. Both take the specs and yield
records as episodes finish (completion order; the sweep sorts them)."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Iterable, Iterator

from simulator.app.compare.plan import EpisodeSpec, PlanError
from simulator.app.compare.worker import crashed_record, init_worker, run_spec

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
        ctx.set_forkserver_preload(["simulator.app.compare.worker", "simulator.plots", "planners.registry"])
        return ctx
    return multiprocessing.get_context("spawn")


def _pool_pass(specs: list[EpisodeSpec], workers: int, ctx):
    """Run ``specs`` in one pool. Returns None when all finished, or, if a worker process died,
    (episodes that had started and not finished, episodes not started)."""
    started = ctx.SimpleQueue()
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(specs))), mp_context=ctx,
                               initializer=init_worker, initargs=(os.getpid(), started))
    finished: set[tuple] = set()
    try:
        try:
            pending = {pool.submit(run_spec, s) for s in specs}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    record = f.result()
                    finished.add(tuple(record["order"]))
                    yield record
        except BrokenProcessPool:
            seen = set()
            while not started.empty():
                seen.add(started.get())
            left = [s for s in specs if s.order not in finished]
            suspects = [s for s in left if s.order in seen]
            if not suspects:
                raise BackendError(
                    "the worker processes died before running any episode (could they not start? "
                    "the sweep's main module must be importable by multiprocessing)"
                ) from None
            return suspects, [s for s in left if s.order not in seen]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        started.close()
    return None


def run_local(specs: Iterable[EpisodeSpec], workers: int) -> Iterator[dict]:
    """A process pool of ``workers`` processes, reused for every episode. If a worker process
    dies (a crash Python cannot catch), the episodes it may have been running are rerun one at a
    time in a pool of their own: the one that kills its worker again is recorded as failed, the
    innocent ones finish, and the rest of the sweep continues in a fresh pool."""
    todo = list(specs)
    ctx = _pool_context()
    while todo:
        broken = yield from _pool_pass(todo, workers, ctx)
        if broken is None:
            return
        suspects, todo = broken
        for spec in suspects:
            if (yield from _pool_pass([spec], 1, ctx)) is not None:
                yield crashed_record(spec)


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
        spec_of = dict(zip(refs, specs))
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    record = ray.get(ref)
                except ray.exceptions.WorkerCrashedError:  # this episode killed its worker
                    record = crashed_record(spec_of[ref])
                except Exception as e:  # run_spec catches planner errors; this is Ray itself
                    raise BackendError(f"a Ray task failed: {e}") from None
                yield record
    finally:
        for ref in refs:
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
        if started_here:
            ray.shutdown()
