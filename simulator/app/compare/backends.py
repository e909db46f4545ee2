"""Where episodes run: a local process pool or a Ray cluster. Both take the specs and yield
records as episodes finish (completion order; the sweep sorts them)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Iterable, Iterator

from simulator.app.compare.plan import EpisodeSpec, PlanError
from simulator.app.compare.worker import crashed_record, init_worker, run_spec

RAY_LOCAL_CPUS = 2
RAY_IN_FLIGHT_PER_CPU = 2  # queued per cluster CPU, so each node has its next episode at hand
RAY_RETRIES = 1  # a task whose worker or node died runs once more before it counts as failed
RAY_CONNECT_TIMEOUT_S = 10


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
    started, pids = ctx.SimpleQueue(), ctx.SimpleQueue()
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(specs))), mp_context=ctx,
                               initializer=init_worker, initargs=(os.getpid(), started, pids))
    finished: set[tuple] = set()
    interrupted = False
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
    except BaseException:  # Ctrl-C, the consumer closing the generator, or an error: the pass is abandoned
        interrupted = True
        raise
    finally:
        if interrupted:  # the running episodes are abandoned: stop their workers instead of waiting for
            _kill_workers(pids)  # them (a hung planner made Ctrl-C wait forever; a review found it)
        pool.shutdown(wait=not interrupted, cancel_futures=True)
        started.close()
        pids.close()
    return None


def _kill_workers(pids) -> None:
    while not pids.empty():
        try:
            os.kill(pids.get(), signal.SIGKILL)
        except OSError:  # already gone
            pass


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


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a ``HOST:PORT`` address, None for ``auto`` and ``ray://...``; PlanError otherwise."""
    if address == "auto" or address.startswith("ray://"):
        return None
    host, sep, port = address.rpartition(":")
    host = host.strip("[]")  # [::1]:6379
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise PlanError(f"--ray-address {address!r}: expected HOST:PORT (the address `ray start --head` prints, "
                        "e.g. 10.0.0.5:6379), auto (the cluster this machine is part of) or ray://HOST:10001")
    return host, int(port)


def check_ray_address(address: str | None) -> None:
    """Refuse a malformed ``--ray-address`` before anything runs."""
    if address is not None:
        _host_port(address)


def _check_reachable(address: str) -> None:
    """Ray's own connect retries for minutes on an address where nothing listens: ask first."""
    target = _host_port(address)
    if target is None:
        return
    try:
        socket.create_connection(target, timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise BackendError(f"nothing answers at --ray-address {address} ({e.strerror or e}): is the head node up? "
                           "`ray start --head` prints the address to pass") from None


def _in_flight_limit(ray, workers: int | None) -> int:
    if workers:
        return workers
    return max(1, RAY_IN_FLIGHT_PER_CPU * int(ray.cluster_resources().get("CPU", 1)))


def _ray_record(ray, ref, spec: EpisodeSpec) -> dict:
    try:
        return ray.get(ref)
    except ray.exceptions.WorkerCrashedError:  # this episode killed its worker, on the retry too
        return crashed_record(spec)
    except ray.exceptions.OutOfMemoryError:  # Ray's memory monitor killed it, on the retry too
        return crashed_record(spec, "out of memory: Ray's memory monitor killed it")
    except Exception as e:  # run_spec catches planner errors; this is Ray itself
        raise BackendError(f"a Ray task failed: {str(e).rstrip('.')}") from None


def run_ray(specs: Iterable[EpisodeSpec], address: str | None, workers: int | None) -> Iterator[dict]:
    """The same episodes as Ray tasks. ``address=None`` starts a local Ray with ``workers`` (default
    2) CPUs; otherwise connects (``auto``, ``ray://host:10001``, ``host:6379``). Cluster nodes must
    have collector-sim installed. Ray reuses worker processes, so planners stay cached there too.

    At most ``workers`` episodes (default: two per cluster CPU) are in flight, submitted in the
    sweep's order as others finish, so a long sweep holds few task references and the longest
    episodes still start first. A task whose worker or node dies is retried once (RAY_RETRIES):
    an episode on a node that went away reruns elsewhere, and one that kills its worker again
    is failed as WorkerDied, as on the local pool."""
    import logging

    ray = ray_module()
    queue = iter(list(specs))
    if address:
        _check_reachable(address)
    started_here = not ray.is_initialized()
    try:
        if started_here:
            opts = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
            if address:
                ray.init(address=address, **opts)
            else:  # OOM kills are retried without end by default; a hog then never lets the sweep end
                os.environ.setdefault("RAY_task_oom_retries", str(RAY_RETRIES))  # (a review found it)
                ray.init(num_cpus=workers or RAY_LOCAL_CPUS, **opts)
    except Exception as e:
        where = f" at {address}" if address else ""
        raise BackendError(f"could not start or reach Ray{where}: {str(e).strip().rstrip('.')}") from None
    task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(run_spec)
    running: dict = {}  # task reference -> its episode
    try:
        limit = _in_flight_limit(ray, workers)
        while True:
            while len(running) < limit and (spec := next(queue, None)) is not None:
                running[task.remote(spec)] = spec
            if not running:
                return
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                yield _ray_record(ray, ref, running.pop(ref))
    finally:
        for ref in running:  # interrupted or failed: stop what is still running
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
        if started_here:
            ray.shutdown()
