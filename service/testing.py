"""Run the real service for tests and benchmarks: uvicorn in a subprocess on a free loopback port,
started as ``python -m service`` starts it (service.server: its connection limits), stopped by its
own process id."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

HOST = "127.0.0.1"
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


class ServiceProcess:
    """``with ServiceProcess(env={...}) as svc: httpx.get(svc.url + "/healthz")``"""

    def __init__(self, app: str = "service.app:app", env: dict[str, str] | None = None,
                 app_dir: Path = ROOT, ready_path: str = "/healthz", start_timeout_s: float = 60.0,
                 extra_pythonpath: list[Path] | None = None):
        self.port = free_port()
        self.url = f"http://{HOST}:{self.port}"
        full_env = {**os.environ, **(env or {})}
        paths = [str(p) for p in (extra_pythonpath or [])] + [str(ROOT)]
        if full_env.get("PYTHONPATH"):
            paths.append(full_env["PYTHONPATH"])
        full_env["PYTHONPATH"] = os.pathsep.join(paths)
        self._log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty server never blocks on it
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.server", app, "--host", HOST, "--port", str(self.port),
             "--no-access-log", "--log-level", "warning", "--app-dir", str(app_dir)],
            cwd=ROOT, env=full_env, stdout=subprocess.DEVNULL, stderr=self._log,
        )
        self._wait_ready(ready_path, start_timeout_s)

    def _wait_ready(self, path: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"uvicorn exited with {self.proc.returncode}: {self.stderr()[-3000:]}")
            try:
                if httpx.get(self.url + path, timeout=1.0).status_code < 500:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"uvicorn did not answer {path} within {timeout_s:.0f} s")

    def stderr(self) -> str:
        """What the server has logged so far."""
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def stop(self) -> None:
        """Stop our own uvicorn by its pid: SIGTERM, then SIGKILL if it does not exit."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()

    def __enter__(self) -> ServiceProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def sample_observations(scenario_path: str | Path = ROOT / "scenarios/diurnal.yaml", count: int = 64,
                        horizon_s: float | None = None) -> list:
    """``count`` Observations spread over one greedy episode of the scenario, as the simulator built
    them (shortened to ``horizon_s`` when given)."""
    from planners.greedy import GreedyPlanner
    from simulator.model import Simulation
    from simulator.scenario import load_scenario

    seen: list = []

    class Recorder(GreedyPlanner):
        def decide(self, obs):
            seen.append(obs)
            return super().decide(obs)

    scenario = load_scenario(scenario_path)
    if horizon_s is not None:
        scenario = scenario.model_copy(update={"horizon_s": float(horizon_s)})
    Simulation(scenario, Recorder(), record=False).run()
    step = max(1, len(seen) // count)
    return seen[::step][:count]


def untrained_dqn_model(folder: Path) -> Path:
    """A four-move DQN model on the ``moves-v1`` encoding with a 256x256 network and untrained
    (seeded) weights: the cost of a network-only DQN (the shipped ``dqn`` also runs lookahead per
    decision), for tests and benchmarks that need a ``dqn`` model of their own.
    Returns the model's stem (``folder/untrained``), which the ``dqn`` planner loads with ``model=``."""
    import torch

    from planners.dqn.checkpoint import KINDS, model_meta, write_model
    from planners.dqn.network import QNetwork

    torch.manual_seed(0)
    spec = KINDS["moves"]
    net = QNetwork(spec["obs_dim"], spec["n_actions"], (256, 256))
    stem = Path(folder) / "untrained"
    write_model(net, model_meta("moves", {"hidden": [256, 256]}, ["service.testing.untrained_dqn_model"]), stem)
    return stem
