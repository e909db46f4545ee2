"""The ``plans`` encoding of the target-picking planners: ``targets`` plus what a planner foresees.

The ``targets`` encoding (``planners.dqn.encoding.encode_targets``) describes each candidate relay
as it is now: its fill, its inflow, how far it is. What it leaves to the network is the arithmetic
of a trip: what there will be to collect on arrival, what the way back costs, what waiting first
would gain. ``lookahead`` (``planners.lookahead``) does that arithmetic for every short plan; this
encoding hands its per-candidate results to the network, so a learner starts from a good planner's
judgement and learns where to depart from it (how long to keep parking, which tour pays over a
whole day) instead of rediscovering bits-per-joule bookkeeping from rewards.

Candidates: lookahead's own candidates, ranked by its round-trip value over every relay (bits on
arrival plus overflow risk, per slot of the trip), so with 50 relays the network sees the 8 that
are worth a trip, not the 8 fullest. Then per candidate, after the 14 ``targets`` features:

- the score of the best plan that heads for it now, as a share of the best plan's score;
- the same for the best plan that first parks on the nearest safe spot;
- whether it is the first stop of lookahead's best plan, started now.

and two global features: the best plan parks first; some plan collects anything. Shares are 0 where
no such plan fits the energy or the plan loses data on balance. Scores are bits per joule of one
observation, so shares are comparable across worlds. Lookahead is stateless and deterministic, so
this encoding is a pure function of the observation, like the others.

``plans-v2`` has the same features but for the pick, which is exactly the first stop lookahead
heads for (v1 flags the higher-ranked of two tied first stops, and nothing when the best plan nets
a loss, where lookahead still heads for the stop that loses least), and it opens the action of
lookahead's pick even where the ``targets`` mask closes it (the relay is empty now but lookahead
expects data by arrival, or the mask's energy slack is stricter than lookahead's guard: 2.7% of its
relay picks over twelve random worlds); the macros guard every move, so the pick is as safe as
lookahead's own move. So the pick is always an action the agent can take, which the margin loss
needs (``lookahead_actions``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from planners.dqn.encoding import CANDIDATES, N_TARGET_ACTIONS, PARK, TARGETS_DIM, encode_targets
from planners.lookahead import LOOKAHEAD
from simulator.observation import Observation

__all__ = ["PLANS_DIM", "PLANS_V2", "PLANS_VERSION", "PLANS_VERSIONS", "best_score", "encode_plans",
           "encode_plans_batch", "encode_plans_v2", "encode_plans_v2_batch", "foreseen_best", "lookahead_actions",
           "plan_features"]

PLANS_VERSION = "plans-v1"
PLANS_V2 = "plans-v2"
PLANS_VERSIONS = (PLANS_VERSION, PLANS_V2)
PLAN_FEATURES = 3  # per candidate: share now, share after parking, lookahead's pick
PLAN_GLOBAL = 2  # the best plan parks first; some plan collects
PLANS_DIM = TARGETS_DIM + CANDIDATES * PLAN_FEATURES + PLAN_GLOBAL


def best_score(now: np.ndarray, later: np.ndarray) -> float:
    """The best plan's score from ``first_stop_values``' arrays (0 when no plan scores above it)."""
    return float(max(now.max(initial=0.0), later.max(initial=0.0)))


def _shares(values: np.ndarray, best: float) -> np.ndarray:
    return np.where(values > 0, values / best, 0.0) if best > 0 else np.zeros_like(values)


def foreseen_best(obs: Observation) -> float:
    """The score of lookahead's best plan (expected bits per joule; 0 if no plan collects)."""
    _, now, later = LOOKAHEAD.first_stop_values(obs)
    return best_score(now, later)


def encode_plans(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (PLANS_DIM,), the action mask (park + one per candidate) and the candidates'
    relay column indices, as ``encode_targets`` returns them."""
    features, mask, cand, _ = plan_features(obs)
    return features, mask, cand


def encode_plans_v2(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``encode_plans`` with lookahead's pick open (``plans-v2``)."""
    features, mask, cand, _ = plan_features(obs, open_pick=True)
    return features, mask, cand


def plan_features(obs: Observation, open_pick: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``encode_plans`` (``open_pick``: of ``plans-v2``) and the best plan's score
    (``foreseen_best``), from one lookahead pass."""
    cand, now, later, plan_pick = LOOKAHEAD.plan_values(obs)
    features, mask, cand = encode_targets(obs, order=cand)
    best = best_score(now, later)
    extra = np.zeros(CANDIDATES * PLAN_FEATURES + PLAN_GLOBAL, dtype=np.float32)
    n = len(cand)
    per = extra[: CANDIDATES * PLAN_FEATURES].reshape(CANDIDATES, PLAN_FEATURES)
    per[:n, 0] = _shares(now, best)
    per[:n, 1] = _shares(later, best)
    if best > 0:
        now_best = now.max(initial=0.0) >= best
        if now_best and not open_pick:
            per[int(np.argmax(now)), 2] = 1.0
        extra[-2] = not now_best
        extra[-1] = 1.0
    if open_pick and plan_pick is not None:  # v2: lookahead's own pick, even of a plan that nets a loss
        per[plan_pick, 2] = 1.0
        mask[1 + plan_pick] = True
    return np.concatenate([features, extra]), mask, cand, best


def lookahead_actions(features: np.ndarray) -> np.ndarray:
    """Lookahead's own pick in target actions, read back from ``plans`` features (rows of PLANS_DIM):
    the candidate its best plan heads for now, else PARK (the best plan parks first, or none
    collects). Executed through the macros this policy already beats lookahead's bits/J on the
    shipped files (docs/dqn.md, "Learning from lookahead"); the DQN's margin loss pulls towards it."""
    start = TARGETS_DIM
    picks = features[:, start:start + CANDIDATES * PLAN_FEATURES].reshape(len(features), CANDIDATES, PLAN_FEATURES)[:, :, 2]
    return np.where(picks.max(axis=1) > 0, picks.argmax(axis=1) + 1, PARK).astype(np.int64)


def encode_plans_v2_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    return encode_plans_batch(observations, open_pick=True)


def encode_plans_batch(observations: Sequence[Observation], open_pick: bool = False
                       ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``encode_plans`` (``open_pick``: ``encode_plans_v2``) of every observation (lookahead scores
    one observation at a time)."""
    rows = [plan_features(o, open_pick)[:3] for o in observations]
    if not rows:
        return np.zeros((0, PLANS_DIM), dtype=np.float32), np.zeros((0, N_TARGET_ACTIONS), dtype=bool), []
    return np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]), [r[2] for r in rows]
