"""Small bodies that used to cost a worker seconds, against the real service (uvicorn on loopback):
a list reports its first wrong element only (``fail_fast``), a 422 lists at most ``MAX_ISSUES``
problems, and a batch's distinct layouts are counted by the planners' own cache keys, so varying
only the safe spots or the energies still pays for every table built."""

from __future__ import annotations

import json

import httpx
import pytest

from planners import navigation
from planners.dqn import encoding_geometry
from planners.greedy import GreedyPlanner
from service.errors import MAX_ISSUES
from service.limits import disk_cells
from simulator.observation import Observation
from tests.service_support import base, client, issue_locs, layout, shared_observations, shared_svc  # noqa: F401


def only_issue(r: httpx.Response) -> dict:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert len(detail) == 1, detail
    return detail[0]


def test_a_batch_of_many_empty_observations_reports_the_first_one(client):
    # 60 kB; validation reported 300,000 missing fields in a 40 MB reply (100,000: 17.6 s, 135 MB)
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": [{}] * 20_000})
    assert r.status_code == 422
    locs = issue_locs(r)
    assert ["body", "observations", 0, "grid_size"] in locs and all(loc[:3] == ["body", "observations", 0] for loc in locs)
    assert len(r.content) < 5000


@pytest.mark.parametrize("column", ["id", "buffered_bits", "last_visited_s"])
def test_a_long_wrong_relay_column_reports_its_first_element(client, base, column):
    obs = json.loads(json.dumps(base))
    obs["relays"][column] = [-1] * 50_000  # every element wrong: 50,000 issues before
    for path, payload, loc in [
        ("/v1/next-move", {"planner": "greedy", "observation": obs}, ["body", "observation"]),
        ("/v1/next-moves", {"planner": "greedy", "observations": [base, obs]}, ["body", "observations", 1]),
    ]:
        r = client.post(path, json=payload)
        issue = only_issue(r)
        assert issue["loc"] == [*loc, "relays", column, 0] and issue["type"] == "greater_than_equal", issue
        assert len(r.content) < 1000


def test_long_valid_lists_are_refused_by_the_limits(client, base):
    spots = {**base, "safe_spots": [[0, 0]] * 5000}
    assert only_issue(client.post("/v1/next-move", json={"planner": "greedy", "observation": spots}))["loc"] == [
        "body", "observation", "safe_spots"]
    moves = {**base, "allowed_moves": ["north"] * 5000}
    assert only_issue(client.post("/v1/next-move", json={"planner": "greedy", "observation": moves}))["loc"] == [
        "body", "observation", "allowed_moves"]
    wide = layout(base, 200, 100, 0.0, safe_spots=2)  # 202 points each: the 11th passes 2048
    issue = only_issue(client.post("/v1/next-moves", json={"planner": "greedy", "observations": [wide] * 12}))
    assert issue["loc"] == ["body", "observations", 10] and "2048" in issue["msg"]


def test_a_422_lists_at_most_max_issues_problems_and_counts_the_rest(client, base):
    wrong = {name: "x" for name in base if name != "relays"}  # every field of the wrong type
    wrong["relays"] = {name: ["x"] for name in base["relays"]}
    r = client.post("/v1/next-move", json={"planner": "greedy", "observation": wrong})
    assert r.status_code == 422
    detail = r.json()["detail"]
    count = len(Observation.model_fields) - 1 + len(base["relays"])  # one problem a field
    assert count > MAX_ISSUES and len(detail) == MAX_ISSUES + 1
    assert detail[-1]["type"] == "too_many_errors" and detail[-1]["loc"] == ["body"]
    assert detail[-1]["msg"] == f"and {count - MAX_ISSUES} more problems"


def _with_spot(obs: dict, i: int) -> dict:
    return {**obs, "safe_spots": [[i % obs["grid_size"], i // obs["grid_size"]]]}


def test_observations_that_differ_only_in_safe_spots_count_as_distinct_layouts(client, base):
    # one layout is 3 relays x the disk of range 19.5 (3,603 cells of the 4,096); before, 256 of
    # them that differed only in their safe spot were one "layout" and built 256 tables in 0.9 s
    near = layout(base, 3, 1000, 19.5, seed=5)
    assert 3 * disk_cells(19.5) <= 4096 < 6 * disk_cells(19.5)
    issue = only_issue(client.post("/v1/next-moves", json={"planner": "greedy", "observations": [
        _with_spot(near, i) for i in range(2)]}))
    assert issue["loc"] == ["body", "observations", 1] and "2 distinct layouts" in issue["msg"]
    energies = [near, {**near, "move_energy_j": near["move_energy_j"] + 1}]
    assert only_issue(client.post("/v1/next-moves", json={"planner": "greedy", "observations": energies}))["loc"] == [
        "body", "observations", 1]
    same = [near] * 2
    assert client.post("/v1/next-moves", json={"planner": "greedy", "observations": same}).status_code == 200


def test_encoder_tables_are_bounded_over_a_batchs_distinct_layouts(client, base):
    # 181^2 x 1 = 32,761 cells, just under the per-observation limit of 32,768: the ninth is over the
    # request's 262,144; before, 256 such observations with as many safe spots built 256 tables in 1.4 s
    empty = {**layout(base, 0, 181, 0.0), "position": [0, 0]}
    issue = only_issue(client.post("/v1/next-moves", json={"planner": "dqn-map", "observations": [
        _with_spot(empty, i) for i in range(9)]}))
    assert issue["loc"] == ["body", "observations", 8] and "9 distinct encoder layouts" in issue["msg"]
    eight = [_with_spot(empty, i) for i in range(8)]
    assert client.post("/v1/next-moves", json={"planner": "dqn-map", "observations": eight}).status_code == 200
    positions = [{**_with_spot(empty, 0), "position": [j, 0]} for j in range(1, 4)]  # one layout, three cells
    assert client.post("/v1/next-moves", json={"planner": "dqn-map", "observations": positions}).status_code == 200


def test_the_service_counts_layouts_as_the_planners_build_them(shared_observations):
    """The keys ``service.limits`` counts are the caches' own: every distinct key builds one table,
    and an observation with a known key builds none."""
    obs = shared_observations[3].model_copy(update={"range_cells": 0.77})  # a range no other test asks for
    variants = [obs, obs.model_copy(update={"safe_spots": [[0, 0]]}), obs.model_copy(update={"move_energy_j": 1.0}),
                obs.model_copy(update={"grid_size": obs.grid_size + 1}), obs.model_copy(update={"range_cells": 0.78})]
    variants = [Observation.model_validate(v.model_dump()) for v in variants]  # fresh lists: no identity fast path
    again = [Observation.model_validate(v.model_dump()) for v in variants]
    for key_of, built, build in [(navigation.layout_key, navigation.layouts_built, navigation.layout),
                                 (encoding_geometry.layout_key, encoding_geometry.layouts_built, encoding_geometry.layout_of)]:
        before = built()
        for v in variants + again:
            build(v)
        assert built() - before == len({key_of(v) for v in variants}) >= 4
    GreedyPlanner().decide(variants[0])  # the planner reads the same cache


def test_an_integral_float_beside_a_big_integer_is_accepted(client, base):
    """The integral-float retry keeps integers beyond 64 bits (orjson read them as floats, and the
    retry then blamed the relay ids for the grid size written as 20.0)."""
    obs = json.loads(json.dumps(base))
    obs["relays"]["id"] = [2**64 + i for i in range(len(obs["relays"]["id"]))]
    answers = []
    for grid in (obs["grid_size"], float(obs["grid_size"])):
        payload = json.dumps({"planner": "greedy", "observation": {**obs, "grid_size": grid}})
        r = client.post("/v1/next-move", content=payload, headers={"content-type": "application/json"})
        assert r.status_code == 200, r.text
        answers.append(r.json())
    assert answers[0] == answers[1]


def test_an_observation_with_no_move_that_stays_on_the_grid_is_refused_naming_allowed_moves(client, base):
    top = {**base, "position": [1, base["grid_size"] - 1], "allowed_moves": ["north"]}
    with pytest.raises(ValueError, match="allowed_moves: none of"):
        Observation.model_validate(top)
    assert Observation.model_validate({**top, "allowed_moves": ["north", "east"]}).allowed_moves
    for planner in ("greedy", "dqn-target", "random"):
        issue = only_issue(client.post("/v1/next-move", json={"planner": planner, "observation": top}))
        assert issue["loc"] == ["body", "observation", "allowed_moves"], issue


@pytest.mark.parametrize("field,value", [("rx_j_per_bit", 1e308), ("time_s", 1e308), ("horizon_s", 1e308),
                                         ("link_rate_bps", 1e300), ("battery_j", 1e300)])
def test_physical_quantities_beyond_any_scenario_are_refused_naming_the_field(client, base, field, value):
    """The Observation takes the scenario's own bounds (simulator.scenario_limits) where a field is a
    scenario's value: before, ``rx_j_per_bit`` 1e308 made the learned planners' encoder divide by
    zero and ``time_s`` = ``horizon_s`` = 1e308 overflowed the random walk, a 422 naming no field."""
    obs = {**base, field: value}
    if field == "battery_j":
        obs["energy_j"] = value
    for planner in ("dqn-target", "random"):
        issue = only_issue(client.post("/v1/next-move", json={"planner": planner, "observation": obs}))
        assert issue["loc"] == ["body", "observation", field] and issue["type"] == "less_than_equal", issue


def test_a_batch_needing_a_round_per_integer_field_is_accepted(base):
    """Each observation writes another integer field as a float; a batch reports its first wrong
    observation only, so the retry takes a round per field (four rounds refused six)."""
    from service.parsing import parse
    from service.schemas import NextMovesRequest

    def floated(obs: dict, field: str) -> dict:
        obs = json.loads(json.dumps(obs))
        if field == "grid_size":
            obs["grid_size"] = float(obs["grid_size"])
        elif field == "position":
            obs["position"] = [float(v) for v in obs["position"]]
        elif field == "safe_spots":
            obs["safe_spots"] = [[float(v) for v in spot] for spot in obs["safe_spots"]]
        else:
            obs["relays"][field] = [float(v) for v in obs["relays"][field]]
        return obs

    fields = ["grid_size", "position", "id", "x", "y", "safe_spots"]
    batch = [floated(base, f) for f in fields]
    request = parse(NextMovesRequest, json.dumps({"planner": "greedy", "observations": batch}))
    want = parse(NextMovesRequest, json.dumps({"planner": "greedy", "observations": [base] * len(fields)}))
    assert request == want


def test_a_slot_or_cell_beyond_any_scenario_is_refused_naming_the_field(client, base):
    for field, value in (("slot_s", 1e308), ("cell_m", 1e308)):
        issue = only_issue(client.post("/v1/next-move", json={"planner": "dqn-target", "observation": {**base, field: value}}))
        assert issue["loc"] == ["body", "observation", field] and issue["type"] == "less_than_equal", issue
