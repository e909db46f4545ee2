"""Run one sweep episode and return a plain, picklable record (what ``store`` persists).

Planners are constructed once per worker process and reused (``run_episode`` calls ``reset``
with the episode's seed), so a long sweep does not pay construction or model loading per episode.
Any exception from constructing or running the planner becomes a ``failed`` record carrying the
error; the sweep goes on.
"""

from __future__ import annotations

import io
import os
import signal
import threading
import time
import traceback

import numpy as np

from simulator.app.compare.plan import EpisodeSpec
from simulator.episode import run_episode

BUFFER_SAMPLES = 120  # points of the buffered-data-over-time curve per episode
_planners: dict[str, object] = {}
_started = None  # local pool: a queue that hears which episode a worker starts


def _planner(name: str):
    from planners.registry import make_planner

    p = _planners.get(name)
    if p is None:
        p = _planners[name] = make_planner(name)
    return p


def _error_text(e: BaseException) -> str:
    text = " ".join(f"{type(e).__name__}: {e}".split())  # one line: it goes into tables
    return text if len(text) <= 500 else text[:497] + "..."


class BufferSampler:
    """Total buffered bits on a fixed time grid, sampled at the first slot end at or after each point."""

    def __init__(self, horizon_s: float, n: int = BUFFER_SAMPLES):
        self.times = np.linspace(0.0, horizon_s, n + 1)[1:]
        self.values: list[int] = []

    def __call__(self, sim) -> None:
        now = sim.env.now
        while len(self.values) < len(self.times) and now >= self.times[len(self.values)] - 1e-9:
            self.values.append(sim.bank.buffered_total_bits)

    def finish(self, sim) -> list[int]:
        final = sim.bank.buffered_total_bits
        return self.values + [final] * (len(self.times) - len(self.values))


def _trajectory_png(sim, title: str) -> bytes:
    import matplotlib.pyplot as plt

    from simulator.plots import draw_trajectory

    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    draw_trajectory(ax, sim, title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def scalar_metrics(metrics: dict) -> dict:
    """The scalar entries of metrics.json (the per-relay list aside), bools as 0/1."""
    out = {}
    for k, v in metrics.items():
        if k in ("scenario", "seed") or isinstance(v, (list, dict)):
            continue
        out[k] = int(v) if isinstance(v, bool) else v
    return out


def base_record(spec: EpisodeSpec) -> dict:
    return {**spec.identity(), "scenario_file": spec.scenario_file, "order": list(spec.order), "pid": os.getpid()}


def crashed_record(spec: EpisodeSpec, why: str = "native crash, signal or exit") -> dict:
    """The record of an episode whose worker process died under it (alone in its pool, so it is
    this episode's doing: a crash in native code, a signal, os._exit...)."""
    record = base_record(spec)
    del record["pid"]
    record.update(status="failed", traceback=None, wall_s=None,
                  error=f"WorkerDied: the worker process died while running this episode ({why})")
    return record


def run_spec(spec: EpisodeSpec) -> dict:
    if _started is not None:
        _started.put(spec.order)
    record = base_record(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    sampler = BufferSampler(spec.scenario.horizon_s)
    try:
        planner = _planner(spec.planner)
        sim, metrics = run_episode(spec.scenario, planner, record=spec.showcase, on_slot=sampler)
    except Exception as e:  # the planner raised, its model is missing, the name is unknown...
        record.update(status="failed", error=_error_text(e), traceback=traceback.format_exc(limit=8))
        record.update(wall_s=round(time.perf_counter() - t0, 4), cpu_s=round(time.process_time() - c0, 4))
        return record
    record.update(
        status="ok",
        error=None,
        metrics=scalar_metrics(metrics),
        relays=metrics["relays"],
        buffered={"t_s": [round(float(t), 3) for t in sampler.times], "bits": sampler.finish(sim)},
    )
    if spec.showcase:
        try:
            record["trajectory_png"] = _trajectory_png(sim, f"{spec.scenario_name} / {spec.planner} / seed {spec.seed}")
        except Exception as e:  # a picture must not fail the episode
            record["trajectory_error"] = _error_text(e)
        try:
            from simulator.replay import episode_page

            record["replay_html"] = episode_page(sim, metrics, f"{spec.scenario_name} / {spec.planner} / seed {spec.seed}")
        except Exception as e:  # nor a replay page
            record["replay_error"] = _error_text(e)
    record.update(wall_s=round(time.perf_counter() - t0, 4), cpu_s=round(time.process_time() - c0, 4))
    return record


# --- worker process set-up --------------------------------------------------------------------


def process_alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, killed but not yet reaped, counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _exit_with(sweep_pid: int) -> None:
    while True:
        time.sleep(0.5)
        if not process_alive(sweep_pid):
            os._exit(0)


def init_worker(sweep_pid: int, started=None, pids=None) -> None:
    """Pool initializer: Ctrl-C is the sweep process's business (it stops the pool), and a worker
    leaves when the sweep's process is gone (e.g. SIGKILLed) instead of lingering. (The sweep
    process is watched by pid: a forkserver worker's parent is the fork server, which itself stays
    up while its workers do.)"""
    global _started
    _started = started
    # One thread per worker for the numeric libraries a planner may load later (torch, MKL,
    # OpenBLAS): the pool already uses every core, and oversubscribed spinning threads ruin the
    # scaling. (Ray does the same for its tasks.)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with, args=(sweep_pid,), daemon=True).start()
    if pids is not None:  # so that an interrupted sweep can stop this worker mid-episode
        pids.put(os.getpid())
