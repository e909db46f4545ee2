"""MaskablePPO zip (or a loaded model) -> the served actor files of ``planners.ppo.network``.

Training side only (imports sb3_contrib). The actor is ``policy.mlp_extractor.policy_net`` (Linear
and one activation kind, repeated) followed by ``policy.action_net``; the value network is not
needed to act and is left out. Anything else in the policy that would change the logits (a
features extractor other than the identity flatten, an observation normaliser) is refused rather
than silently dropped.

    python -m planners.ppo.export runs/ppo/ppo.zip --out planners/ppo/models/target
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torch import nn

from planners.dqn.encodings import TARGET_ENCODINGS
from planners.ppo.network import ActorMLP, actor_meta, write_actor

ACTIVATION_NAMES = {nn.Tanh: "tanh", nn.ReLU: "relu"}


def actor_from_policy(policy) -> ActorMLP:
    """An ``ActorMLP`` holding a copy of a MaskableActorCriticPolicy's actor weights."""
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(policy.pi_features_extractor, FlattenExtractor):
        raise ValueError(f"policy: features extractor {type(policy.pi_features_extractor).__name__} "
                         "is not supported (only the flatten extractor of an MlpPolicy)")
    linears, acts = [], set()
    for m in policy.mlp_extractor.policy_net:
        if isinstance(m, nn.Linear):
            linears.append(m)
        elif type(m) in ACTIVATION_NAMES:
            acts.add(ACTIVATION_NAMES[type(m)])
        else:
            raise ValueError(f"policy: layer {type(m).__name__} in policy_net is not supported")
    if len(acts) > 1 or (linears and not acts):
        raise ValueError(f"policy: needs one activation kind between layers, found {sorted(acts) or 'none'}")
    activation = acts.pop() if acts else "tanh"
    head = policy.action_net
    in_dim = linears[0].in_features if linears else head.in_features
    net = ActorMLP(in_dim, head.out_features, tuple(l.out_features for l in linears), activation)
    with torch.no_grad():
        for mine, theirs in zip([*net.hidden, net.head], [*linears, head]):
            mine.weight.copy_(theirs.weight.detach().cpu())
            mine.bias.copy_(theirs.bias.detach().cpu())
    net.eval()
    return net


def export_model(model, stem: Path, command: list[str] | None = None, extra: dict | None = None,
                 encoding: str | None = None) -> tuple[Path, Path]:
    """Write ``stem.safetensors`` + ``stem.json`` from a MaskablePPO (or the path of its zip);
    ``encoding``: the target encoding it was trained on (None: the one of its input width, if only
    one encoding has that width)."""
    if isinstance(model, (str, Path)):
        from sb3_contrib import MaskablePPO

        model = MaskablePPO.load(str(model), device="cpu")
    net = actor_from_policy(model.policy)
    hyper = {k: _plain(getattr(model, k)) for k in ("gamma", "gae_lambda", "n_steps", "batch_size", "n_epochs",
                                                    "ent_coef", "vf_coef", "learning_rate", "seed")
             if hasattr(model, k)}
    info = {"ppo": hyper, "num_timesteps": int(model.num_timesteps), **(extra or {})}
    meta = actor_meta(tuple(l.out_features for l in net.hidden), net.activation, command or [], info,
                      _encoding_of(model.observation_space.shape[0], encoding))
    return write_actor(net, meta, Path(stem))


def _encoding_of(obs_dim: int, named: str | None = None) -> str:
    """The target encoding a policy of that input width reads: ``named`` if its width fits, else the
    one encoding of that width (plans-v1 and plans-v2 share theirs: name it then)."""
    found = [v for v, e in TARGET_ENCODINGS.items() if e.dim == obs_dim and named in (None, v)]
    if len(found) != 1:
        known = "no known target encoding" if not found else f"one of {found}: give --encoding"
        raise ValueError(f"a policy with {obs_dim} inputs reads {known}" + (f" (named: {named})" if named else ""))
    return found[0]


def _plain(v):
    return v if isinstance(v, (int, float, str, bool, type(None))) else repr(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m planners.ppo.export", description=__doc__.splitlines()[0])
    ap.add_argument("zip", type=Path, help="a MaskablePPO .zip")
    ap.add_argument("--out", type=Path, required=True, help="model stem to write (STEM.safetensors, STEM.json)")
    ap.add_argument("--encoding", default=None, help="the target encoding it was trained on (default: the "
                    "zip's sidecar run.json, else the one of its input width)")
    ap.add_argument("--command", default=None, help="JSON list: the training command to record (default: "
                    "the zip's sidecar run.json if any)")
    args = ap.parse_args(argv)
    if not args.zip.is_file():
        print(f"error: {args.zip}: no such file", file=sys.stderr)
        return 2
    command, extra, encoding = [], {}, args.encoding
    sidecar = args.zip.with_name("run.json")
    if sidecar.is_file():
        run = json.loads(sidecar.read_text(encoding="utf-8"))
        command, extra = run.get("command", []), {"run": run.get("spec", {})}
        encoding = encoding or run.get("spec", {}).get("encoding")
    if args.command:
        command = json.loads(args.command)
    try:
        weights, info = export_model(args.zip, args.out, command, extra, encoding)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {weights}, {info}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
