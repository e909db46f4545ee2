"""A real Ray cluster on this machine, started the way a user starts one: ``ray start --head`` and
then ``ray start --address HEAD`` for each further node (here on the same machine), with the
cluster's authentication token in a file every node and driver is pointed at.

Each ``ray start`` runs in the foreground (``--block``: it tears its daemons down on SIGTERM) in a
process group of its own, so the cluster is stopped by the pids started here: worker nodes first
(a node drains while the head's GCS still answers), then the head, then a SIGKILL to each node's
process group for anything still up; ``stop`` reports any process of this cluster that survived.

Ray has no flag to keep its servers on the loopback interface: it turns ``127.0.0.1`` into the
machine's address (``services.resolve_ip_for_localhost``) and listens on every interface. The
token (Ray's default authentication, kept in the cluster's temp dir) is what keeps others out.
Every port is a free one picked here, so the cluster does not collide with another Ray on the
machine; each node gets one CPU and a small object store.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RAY = Path(sys.executable).with_name("ray")
OBJECT_STORE_BYTES = 100 * 2**20  # Ray's floor is 75 MiB
STOP_WAIT_S = 45  # a node drains for up to 30 s on SIGTERM
# Waits for the cluster's nodes (run as a driver in a subprocess): prints the alive node ids, the head's first.
_WAIT_FOR_NODES = """
import json, sys, time
import ray
ray.init(address=sys.argv[1], log_to_driver=False, logging_level="ERROR")
deadline = time.monotonic() + float(sys.argv[3])
while True:
    alive = [n["NodeID"] for n in sorted(ray.nodes(), key=lambda n: "node:__internal_head__" not in n["Resources"])
             if n["Alive"]]
    if len(alive) >= int(sys.argv[2]) or time.monotonic() > deadline:
        break
    time.sleep(0.2)
print(json.dumps(alive))
"""


class RayUnavailable(RuntimeError):
    """Ray itself could not start a cluster on this machine (nothing of the project ran yet)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_options(temp_dir: Path) -> list[str]:
    ports = ("--node-manager-port", "--object-manager-port", "--metrics-export-port", "--runtime-env-agent-port",
             "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port")
    return [
        "--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--object-store-memory", str(OBJECT_STORE_BYTES),
        *[a for p in ports for a in (p, str(free_port()))],
        "--temp-dir", str(temp_dir), "--include-log-monitor", "false", "--disable-usage-stats", "--block",
    ]


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def _processes_mentioning(marker: str, groups: set[int]) -> list[tuple[int, str]]:
    """(pid, command) of every process in one of ``groups`` or whose command line or environment
    names ``marker`` (each Ray process of this cluster has its temp dir in one of them)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            state, _, pgid = (entry / "stat").read_text().rsplit(")", 1)[1].split()[:3]
            if state == "Z":  # already dead, waiting to be reaped by its parent
                continue
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            environ = (entry / "environ").read_bytes().decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        if int(pgid) in groups or marker in cmd or marker in environ:
            found.append((int(entry.name), cmd[:120]))
    return found


class LocalRayCluster:
    """``LocalRayCluster.start(nodes=2)``: a head and ``nodes - 1`` worker nodes; ``address`` is
    the head's GCS (what ``--ray-address`` takes), ``env`` the environment a driver needs (the
    token), ``node_ids`` the nodes that joined (the head's first). ``node_env`` is added to every node's environment
    (Ray workers inherit the node's, not the driver's)."""

    def __init__(self, temp_dir: Path, env: dict[str, str]):
        self.temp_dir = temp_dir
        self.env = env
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.node_ids: list[str] = []
        self.processes: list[subprocess.Popen] = []

    @classmethod
    def start(cls, nodes: int = 2, timeout_s: float = 90, node_env: dict[str, str] | None = None) -> "LocalRayCluster":
        if not RAY.is_file():
            raise RayUnavailable(f"no Ray command line next to this Python ({RAY})")
        temp_dir = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))  # short: Ray's unix sockets live under it
        env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "RAY_AUTH_TOKEN")}
        # The token as a user makes it (`ray get-auth-token --generate` writes ~/.ray/auth_token),
        # with HOME pointed at the temp dir so the real home is left alone.
        token = subprocess.run([str(RAY), "get-auth-token", "--generate"], env={**env, "HOME": str(temp_dir)},
                               capture_output=True, text=True, timeout=60)
        token_file = temp_dir / ".ray" / "auth_token"
        if token.returncode != 0 or not token_file.is_file():
            shutil.rmtree(temp_dir, ignore_errors=True)
            raise RayUnavailable(f"`ray get-auth-token --generate` failed: {token.stderr.strip()[-500:]}")
        env["RAY_AUTH_TOKEN_PATH"] = str(token_file)
        cluster = cls(temp_dir, env)
        try:
            cluster._start_nodes(nodes, time.monotonic() + timeout_s, {**env, **(node_env or {})})
        except BaseException:
            cluster.stop()
            raise
        return cluster

    def _launch(self, name: str, args: list[str], env: dict[str, str]) -> subprocess.Popen:
        log = open(self.temp_dir / f"{name}.log", "w")
        with log:
            proc = subprocess.Popen([str(RAY), "start", *args, *_node_options(self.temp_dir)], env=env,
                                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        self.processes.append(proc)
        return proc

    def _check_alive(self, what: str) -> None:
        for i, proc in enumerate(self.processes):
            if proc.poll() is not None:
                name = "head" if i == 0 else f"worker{i}"
                raise RayUnavailable(f"`ray start` of the {name} node exited ({proc.returncode}) while "
                                     f"waiting for {what}:\n{_tail(self.temp_dir / f'{name}.log')}")

    def _start_nodes(self, nodes: int, deadline: float, env: dict[str, str]) -> None:
        self._launch("head", ["--head", "--port", str(self.port), "--include-dashboard", "false",
                              "--dashboard-port", str(free_port())], env)
        while subprocess.run([str(RAY), "status", "--address", self.address], env=env, capture_output=True,
                             timeout=60).returncode != 0:
            self._check_alive("the head's GCS")
            if time.monotonic() > deadline:
                raise RayUnavailable(f"the Ray head at {self.address} did not answer `ray status` in time")
            time.sleep(0.5)
        for i in range(1, nodes):
            self._launch(f"worker{i}", ["--address", self.address], env)
        wait_s = max(1.0, deadline - time.monotonic())
        probe = subprocess.run([sys.executable, "-c", _WAIT_FOR_NODES, self.address, str(nodes), str(wait_s)],
                               env=env, capture_output=True, text=True, timeout=wait_s + 60)
        self._check_alive(f"{nodes} nodes")
        if probe.returncode != 0:
            raise RayUnavailable(f"a driver could not join the Ray cluster at {self.address}: {probe.stderr.strip()[-800:]}")
        self.node_ids = json.loads(probe.stdout.strip().splitlines()[-1])
        if len(self.node_ids) < nodes:
            raise RayUnavailable(f"only {len(self.node_ids)} of {nodes} Ray nodes joined {self.address} in time")

    def lose_node(self, index: int) -> None:
        """The node started ``index``-th (0 is the head) goes away at once, like a machine that
        died: SIGKILL to its process group (its raylet and agents; its Ray workers, which Ray
        puts in groups of their own, exit when their raylet is gone)."""
        proc = self.processes[index]
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()

    def stop(self) -> list[tuple[int, str]]:
        """Stop every node by the pid started here; returns the processes of this cluster that were
        still running afterwards (killed by pid), which should be none."""
        for proc in reversed(self.processes):  # worker nodes first, the head last
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # the node's own group: anything it left up
            except (ProcessLookupError, PermissionError):
                pass
            proc.wait()
        groups = {p.pid for p in self.processes}
        left = _processes_mentioning(str(self.temp_dir), groups)
        for _ in range(20):
            if not left:
                break
            time.sleep(0.25)
            left = _processes_mentioning(str(self.temp_dir), groups)
        for pid, _ in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(self.temp_dir, ignore_errors=True)
        return left
