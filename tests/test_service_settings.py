"""Settings come from COLLECTOR_SIM_* environment variables; a bad one stops the service at start
with one line naming the variable, not a traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from service.settings import BadSetting, ServiceSettings, get_settings
from service.testing import ROOT, free_port
from tests.service_support import shared_observations  # noqa: F401


@pytest.mark.parametrize("var,value,needle", [
    ("COLLECTOR_SIM_MAX_BODY_BYTES", "lots", "COLLECTOR_SIM_MAX_BODY_BYTES"),
    ("COLLECTOR_SIM_MAX_BATCH", "0", "COLLECTOR_SIM_MAX_BATCH"),
    ("COLLECTOR_SIM_PLANNERS", "greedy,tsp", "JSON"),
    ("COLLECTOR_SIM_API_KEY", "", "COLLECTOR_SIM_API_KEY: Value error, is empty"),  # not: no authentication
    ("COLLECTOR_SIM_API_KEY", "   ", "COLLECTOR_SIM_API_KEY"),
])
@pytest.mark.parametrize("command", [["-m", "uvicorn", "service.app:app", "--host", "127.0.0.1"],
                                     ["-m", "service", "--host", "127.0.0.1"]])  # the README's: it printed a traceback
def test_a_bad_setting_stops_the_service_with_one_clear_line(var, value, needle, command):
    env = {**os.environ, var: value, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, *command, "--port", str(free_port())], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "bad setting" in r.stderr and needle in r.stderr
    assert "Traceback" not in r.stderr


def test_settings_read_the_environment(monkeypatch):
    monkeypatch.setenv("COLLECTOR_SIM_API_KEY", "k")
    monkeypatch.setenv("COLLECTOR_SIM_PLANNER_MODELS", '{"mine": "/models/mine.safetensors"}')
    monkeypatch.setenv("COLLECTOR_SIM_DQN_MODEL_PATH", "/models/dqn")
    s = ServiceSettings()
    assert s.api_key == "k" and s.cors_origins == [] and s.max_body_bytes == 512 * 1024 and s.max_batch == 256
    assert (s.max_grid_size, s.max_relays, s.max_safe_spots, s.max_range_cells) == (1024, 256, 64, 20)
    assert (s.max_layout_cells, s.max_request_points, s.max_tsp_relays, s.max_connections) == (4096, 2048, 14, 1000)
    assert not s.docs
    assert str(s.model_path_for("dqn")) == "/models/dqn" and str(s.model_path_for("mine")) == "/models/mine.safetensors"
    assert s.model_path_for("greedy") is None
    get_settings.cache_clear()
    monkeypatch.setenv("COLLECTOR_SIM_SESSION_TTL_S", "-3")
    with pytest.raises(BadSetting, match="COLLECTOR_SIM_SESSION_TTL_S"):
        get_settings()
    get_settings.cache_clear()


def test_python_m_service_serves_the_chosen_planners():
    import time

    import httpx

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "service", "--port", str(port), "--planners", "greedy,tsp",
                             "--log-level", "warning"], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                listed = httpx.get(f"http://127.0.0.1:{port}/v1/planners", timeout=1).json()["planners"]
                break
            except httpx.HTTPError:
                assert proc.poll() is None and time.monotonic() < deadline
                time.sleep(0.1)
        assert [p["name"] for p in listed] == ["greedy", "tsp"]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_python_m_service_refuses_a_missing_model(tmp_path):
    r = subprocess.run([sys.executable, "-m", "service", "--dqn-model", str(tmp_path / "nope")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_per_planner_limits_must_be_positive():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="at least 1"):
        ServiceSettings(planner_max_batch={"dqn": 0})
    s = ServiceSettings(planner_max_batch={"dqn": 3}, planner_max_points={"dqn": 100})
    assert s.batch_limit("dqn") == 3 and s.points_limit("dqn") == 100
    assert s.batch_limit("dqn", costly=True) == 3  # a limit by name wins over the costly one
    assert s.batch_limit("greedy") == s.max_batch and s.points_limit("greedy") == s.max_request_points
    assert s.batch_limit("x", costly=True) == s.costly_max_batch == 8
    assert s.points_limit("x", costly=True) == s.costly_max_points == 512


def test_the_smaller_limits_follow_the_model_served(tmp_path):
    """A planner is costly when its decisions cost lookahead's: lookahead, and a learned planner whose
    loaded model reads lookahead's choice or flies the macro switch (which asks lookahead every slot
    of a trip). So dqn served with the network-only model gets the general limits, with the shipped
    (lookahead-reading) one the costly limits; ppo-target's shipped model has the switch, the same
    network without it does not."""
    import json
    import shutil

    from planners.dqn.planner import MODELS
    from planners.ppo.planner import MODELS as PPO_MODELS
    from service.planner_pool import PlannerPool

    s = ServiceSettings()
    shipped = PlannerPool(None, None, ["dqn", "dqn-target", "lookahead", "greedy", "ppo-target"]).load().entries
    network = PlannerPool({"dqn": MODELS / "moves-v1"}, None, ["dqn"]).load().entries["dqn"]
    costly = {name: e.costly for name, e in shipped.items()}
    assert costly == {"dqn": True, "dqn-target": True, "lookahead": True, "greedy": False, "ppo-target": True}
    assert not network.costly and network.planner.encoding.version == "moves-v1"
    assert [s.batch_limit(n, e.costly) for n, e in shipped.items() if e.costly] == [8, 8, 8, 8]
    plain = tmp_path / "plain"  # the shipped PPO network, no switch: its targets-v2 encoding asks no lookahead
    shutil.copy(PPO_MODELS / "target.safetensors", plain.with_suffix(".safetensors"))
    meta = json.loads((PPO_MODELS / "target.json").read_text())
    del meta["run"]["macro_switch"]
    plain.with_suffix(".json").write_text(json.dumps(meta))
    ppo = PlannerPool({"ppo-target": plain}, None, ["ppo-target"]).load().entries["ppo-target"]
    assert ppo.planner is not None and not ppo.costly and s.batch_limit("ppo-target", ppo.costly) == s.max_batch
    assert s.batch_limit("dqn", network.costly) == s.max_batch == 256
    assert s.points_limit("dqn", network.costly) == s.max_request_points


def test_a_lowered_points_limit_binds_a_request_of_one_observation(shared_observations):
    """Found by a review: the per-request points limit was checked only for batches of two or more,
    so a single observation passed a lowered, advertised limit."""
    from service import limits
    from simulator.observation import Observation
    from tests.service_support import layout

    s = ServiceSettings(planner_max_points={"greedy": 50}, costly_max_points=100)
    one = Observation.model_validate(layout(shared_observations[0].model_dump(mode="json"), 60, 100, 0.0, 2))
    issue = limits.check([one], s, "greedy", lambda i: ["observation"])
    assert issue is not None and issue["loc"] == ["body", "observation"]
    assert issue["msg"].startswith("62 relays and safe spots; this service takes at most 50"), issue["msg"]
    assert limits.check([one], s, "lookahead", lambda i: ["observation"], costly=True) is None  # 62 <= 100
    assert limits.check([one], ServiceSettings(), "greedy", lambda i: ["observation"]) is None
