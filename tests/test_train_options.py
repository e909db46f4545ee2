"""``collector-sim train``'s reward, encoding and hover options: bad values are refused up front
with the option named, and a short run records what it was given in its model file."""

from __future__ import annotations

import json

import pytest

from tests.support import invoke


@pytest.mark.parametrize("args, message", [
    (["--encoding", "plans-v9"], "--encoding"),
    (["-p", "dqn", "--encoding", "plans-v1"], "--encoding"),
    (["-p", "dqn", "--reward", "relative"], "--reward"),
    (["--hover", "sometimes"], "--hover"),
    (["-p", "dqn-target", "--expert-margin", "1"], "--expert-margin"),  # needs the plans encoding
    (["-p", "dqn-map", "--expert-margin", "1"], "--expert-margin"),
    (["--bootstrap", "best"], "--bootstrap"),
    (["--behaviour", "lookahead"], "--behaviour"),
    (["-p", "dqn-target", "--bootstrap", "expert"], "--bootstrap expert"),  # needs the plans encoding
    (["-p", "dqn-target", "--encoding", "plans-v2", "--deviate-margin", "-1"], "--deviate-margin"),
    (["-p", "dqn", "--deviate-margin", "0.3"], "--deviate-margin"),  # moves-v1 does not carry lookahead's move
    (["-p", "dqn-target", "--macro-switch", "1.5"], "--macro-switch"),
    (["-p", "dqn", "--macro-switch", "0.5"], "--macro-switch"),
    (["--batch", "128", "--memory", "100"], "no update would run"),  # it trained nothing and exited 0
    (["--learning-starts", "1200", "--memory", "1000"], "no update would run"),
    (["--seed", str(2**64)], "--seed"),  # torch.manual_seed overflowed
    (["--memory", str(10**20)], "GiB"),  # an int64 product overflowed before the budget check
    (["--energy-price", "inf"], "--energy-price"),
    (["--lr", "1e30"], "--lr"),
])
def test_bad_training_options_are_refused(tmp_path, args, message):
    result = invoke("train", "--steps", "10", "--out", tmp_path / "run", *args)
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "run" / "model.json").exists()


def _short_run(tmp_path, steps: int, *options) -> dict:
    """A short dqn-target run with ``options``; its model.json."""
    out = tmp_path / "run"
    n = str(steps)
    result = invoke("train", "-p", "dqn-target", "--steps", n, *options, "--eval-every", n, "--checkpoint-every", n,
                    "--learning-starts", str(steps // 4), "--out", out)
    assert result.exit_code == 0, result.output
    return json.loads((out / "model.json").read_text())


def test_a_plans_run_records_its_encoding_reward_and_hover_rule(tmp_path):
    meta = _short_run(tmp_path, 200, "--encoding", "plans-v1", "--reward", "relative", "--price-share", "0.7",
                      "--hover", "never")
    assert meta["encoding_version"] == "plans-v1" and meta["obs_dim"] == 154
    assert meta["run"]["reward"] == "relative" and meta["run"]["price_share"] == 0.7 and meta["run"]["hover"] is False


def test_an_expert_margin_run_records_its_weight_and_margin(tmp_path):
    meta = _short_run(tmp_path, 120, "--encoding", "plans-v2", "--expert-margin", "0.5", "--margin", "0.3",
                      "--eps-start", "0.2")
    assert meta["encoding_version"] == "plans-v2"
    assert (meta["config"]["expert_margin"], meta["config"]["margin"], meta["config"]["eps_start"]) == (0.5, 0.3, 0.2)


def test_an_expert_bootstrap_run_records_it_and_its_models_act_with_the_margin(tmp_path):
    meta = _short_run(tmp_path, 120, "--encoding", "plans-v2", "--bootstrap", "expert", "--behaviour", "expert",
                      "--deviate-margin", "0.4", "--n-step", "1")
    cfg = meta["config"]
    assert (cfg["bootstrap"], cfg["behaviour"], cfg["deviate_margin"], cfg["n_step"]) == ("expert", "expert", 0.4, 1)
    from planners.dqn.planner import DQNTargetPlanner

    assert DQNTargetPlanner(model=tmp_path / "run" / "model").deviate_margin == 0.4


def test_a_macro_switch_run_records_it_and_its_model_flies_by_it(tmp_path):
    meta = _short_run(tmp_path, 80, "--encoding", "plans-v2", "--macro-switch", "0.6")
    assert meta["run"]["macro_switch"] == 0.6
    from planners.dqn.planner import DQNTargetPlanner

    assert DQNTargetPlanner(model=tmp_path / "run" / "model").macro_switch == 0.6
