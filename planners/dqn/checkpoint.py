"""Model and checkpoint files: weights in safetensors, everything else in JSON beside them.

A model is ``NAME.safetensors`` (the policy network) plus ``NAME.json`` (kind, encoding version,
network config, training command). A checkpoint folder adds the target network, Adam's state, the
replay memory and the run state needed to continue exactly (``save_run`` / ``read_run`` +
``restore_run``). Loading checks everything it can and
raises ``CheckpointError`` with a message naming the file and the problem.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load_file as load_np
from safetensors.numpy import save_file as save_np
from safetensors.torch import load_file, save_file

from planners.dqn.encoding import MOVES_DIM, MOVES_VERSION, N_MOVES, N_TARGET_ACTIONS, TARGETS_DIM, TARGETS_VERSION
from planners.dqn.map_encoding import MAP_DIM, MAP_VERSION
from planners.dqn.encodings import encodings_of
from simulator import atomic

KINDS = {
    "moves": {"version": MOVES_VERSION, "obs_dim": MOVES_DIM, "n_actions": N_MOVES},
    "targets": {"version": TARGETS_VERSION, "obs_dim": TARGETS_DIM, "n_actions": N_TARGET_ACTIONS},
    "map-moves": {"version": MAP_VERSION, "obs_dim": MAP_DIM, "n_actions": N_MOVES},  # dqn-map
}
FORMAT = "collector-sim-dqn/1"


class CheckpointError(ValueError):
    """A model or checkpoint cannot be used; the message says which file and why."""


def save_tensors(tensors: dict[str, torch.Tensor], path: Path) -> None:
    with atomic.atomic_path(path) as tmp:
        # clone(): a tensor may be a view sharing memory with others (Adam's step counters)
        save_file({k: v.detach().clone() for k, v in tensors.items()}, str(tmp))


def save_arrays(arrays: dict[str, np.ndarray], path: Path) -> None:
    with atomic.atomic_path(path) as tmp:
        save_np({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp))


def read_json(path: Path, fmt: str = FORMAT, what: str = "collector-sim DQN file") -> dict:
    """A model or checkpoint JSON file whose ``format`` is ``fmt``, else CheckpointError naming it."""
    if not path.is_file():
        raise CheckpointError(f"{path}: missing")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        got = data.get("format") if isinstance(data, dict) else None
        raise CheckpointError(f"{path}: not a {what} (format {got!r}, expected {fmt!r})")
    return data


def _read_safetensors(path: Path, loader):
    if not path.is_file():
        raise CheckpointError(f"{path}: missing")
    try:
        return loader(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{path}: unreadable or truncated safetensors file ({e})") from None


def read_tensors(path: Path) -> dict[str, torch.Tensor]:
    return _read_safetensors(path, load_file)


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    return _read_safetensors(path, load_np)


def _input(kind: str, version: str | None) -> tuple[str, int]:
    """(encoding version, input width) of a model of that kind: a target-picking model may read
    any target encoding, a four-move model any move encoding (planners.dqn.encodings); the map
    model has its own."""
    spec = KINDS[kind]
    known = encodings_of(kind)
    if version in known:
        return version, known[version].dim
    return spec["version"], spec["obs_dim"]


def model_meta(kind: str, config: dict, command: list[str], extra: dict | None = None,
               encoding: str | None = None) -> dict:
    spec = KINDS[kind]
    version, obs_dim = _input(kind, encoding)
    return {
        "format": FORMAT,
        "kind": kind,
        "encoding_version": version,
        "obs_dim": obs_dim,
        "n_actions": spec["n_actions"],
        "config": config,
        "command": command,
        **(extra or {}),
    }


def check_meta(meta: dict, source: Path) -> None:
    kind = meta.get("kind")
    if kind not in KINDS:
        raise CheckpointError(f"{source}: kind {kind!r} is not one of {sorted(KINDS)}")
    spec = dict(KINDS[kind])
    spec["version"], spec["obs_dim"] = _input(kind, meta.get("encoding_version"))
    if meta.get("encoding_version") != spec["version"]:
        raise CheckpointError(
            f"{source}: encoding_version {meta.get('encoding_version')!r} does not match this code's "
            f"{spec['version']!r}; retrain the model"
        )
    for key in ("obs_dim", "n_actions"):
        check_count(meta, key, spec[key], source)
    if not isinstance(meta.get("config", {}), dict):
        raise CheckpointError(f"{source}: config must be an object, got {type(meta.get('config')).__name__}")


def check_count(meta: dict, key: str, want: int, source: Path) -> None:
    """``meta[key]`` is the integer ``want`` (129.0 is not: the network's layers need an int)."""
    if type(meta.get(key)) is not int or meta[key] != want:
        raise CheckpointError(f"{source}: {key} {meta.get(key)!r}, this code expects {want}")


def network_shape(meta: dict, source: Path, default_hidden: tuple[int, ...]) -> tuple[tuple[int, ...], bool]:
    """(hidden widths, dueling) from a checked model's config."""
    cfg = meta.get("config", {})
    try:
        hidden = tuple(int(h) for h in cfg.get("hidden", default_hidden))
    except (TypeError, ValueError):
        hidden = ()
    if not hidden or min(hidden) <= 0:
        raise CheckpointError(f"{source}: config.hidden must be a list of positive layer widths")
    return hidden, bool(cfg.get("dueling", False))


def load_state_dict(module: torch.nn.Module, tensors: dict[str, torch.Tensor], source: Path) -> None:
    want = module.state_dict()
    missing = sorted(set(want) - set(tensors))
    if missing:
        raise CheckpointError(f"{source}: missing tensor(s) {missing[:4]}")
    for k, v in want.items():
        if tensors[k].shape != v.shape:
            raise CheckpointError(f"{source}: tensor {k} has shape {tuple(tensors[k].shape)}, the network needs {tuple(v.shape)}")
    module.load_state_dict({k: tensors[k] for k in want})


def write_model(module: torch.nn.Module, meta: dict, stem: Path) -> tuple[Path, Path]:
    """Write ``stem.safetensors`` and ``stem.json``; the JSON goes last so a reader sees a whole model."""
    weights, info = stem.with_suffix(".safetensors"), stem.with_suffix(".json")
    save_tensors(module.state_dict(), weights)
    atomic.write_text(info, json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return weights, info


def model_files(path: str | Path) -> tuple[Path, Path, Path]:
    """(stem.json, stem.safetensors, stem) of a model named by either file or by its stem."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    info, weights = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
    if not weights.is_file() and not info.is_file():
        raise CheckpointError(f"{p}: no model there (expected {weights.name} and {info.name})")
    return info, weights, stem


def read_model(path: str | Path) -> tuple[dict, dict[str, torch.Tensor], Path]:
    """Read a model given its .safetensors or .json path (or the stem); returns meta, tensors, stem."""
    info, weights, stem = model_files(path)
    meta = read_json(info)
    check_meta(meta, info)
    return meta, read_tensors(weights), stem


# --- checkpoint folders ----------------------------------------------------------------------


def write_checkpoint(out: Path, step: int, files: dict[str, dict], meta: dict) -> Path:
    """Write a complete checkpoint folder, then point ``latest.json`` at it, then drop older ones.

    A kill at any moment leaves ``latest.json`` naming a complete folder (or no checkpoint yet).
    """
    final = out / f"checkpoint-{step:09d}"
    tmp = out / f".checkpoint-{step:09d}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, content in files.items():
        if content["type"] == "torch":
            save_tensors(content["data"], tmp / name)
        else:
            save_arrays(content["data"], tmp / name)
    atomic.write_text(tmp / "checkpoint.json", json.dumps(meta, indent=1, sort_keys=True) + "\n")
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    atomic.write_text(out / "latest.json", json.dumps({"format": FORMAT, "checkpoint": final.name}) + "\n")
    for old in out.glob("checkpoint-*"):
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(out: Path) -> Path:
    pointer = out / "latest.json"
    if not out.is_dir():
        raise CheckpointError(f"{out}: no such run folder")
    if not pointer.is_file():
        raise CheckpointError(f"{out}: no checkpoint to resume from (latest.json is missing)")
    data = read_json(pointer)
    folder = out / str(data.get("checkpoint", ""))
    if not folder.is_dir() or folder.parent != out:
        raise CheckpointError(f"{pointer}: names checkpoint {data.get('checkpoint')!r}, which does not exist")
    return folder


def read_checkpoint_meta(folder: Path) -> dict:
    meta = read_json(folder / "checkpoint.json")
    check_meta(meta, folder / "checkpoint.json")
    return meta


def read_run(out: Path) -> tuple[Path, dict]:
    """The run folder's latest checkpoint folder and its metadata."""
    folder = latest_checkpoint(out)
    return folder, read_checkpoint_meta(folder)


# --- a trainer's state -----------------------------------------------------------------------


def save_run(t) -> Path:
    """Write a checkpoint of trainer ``t`` (a ``planners.dqn.train.Trainer``: this module reads its
    attributes and does not import it, so the file format stays below the training loop) into its run
    folder (see ``write_checkpoint``)."""
    a = t.agent
    opt = a.optimizer_state()
    opt_tensors = {f"{i}.{k}": v for i, st in opt["state"].items() for k, v in st.items()}
    queues = {}
    for i, s in enumerate(t.slots):
        for j, (o, act, r, g, expert) in enumerate(s.queue):
            queues[f"q{i}.{j}.obs"] = np.asarray(o, dtype=np.float32)
            queues[f"q{i}.{j}.arg"] = np.array([act, r, g, expert], dtype=np.float64)
    meta = t.model_meta()
    meta.update(
        step=t.step, episodes=t.episodes, updates=a.updates, last_loss=t.last_loss,
        recent_returns=list(t.recent_returns), log_rows=t.log_rows, envs=[s.record() for s in t.slots],
        best_score=t.best_score, queue_lengths=[len(s.queue) for s in t.slots],
        rng={"act": t.rng.bit_generator.state, "env": t.env_rng.bit_generator.state,
             "replay": t.memory.rng.bit_generator.state},
        optimizer_groups=opt["param_groups"],
    )
    files = {
        "policy.safetensors": {"type": "torch", "data": a.policy.state_dict()},
        "target.safetensors": {"type": "torch", "data": a.target.state_dict()},
        "optimizer.safetensors": {"type": "torch", "data": opt_tensors or {"empty": torch.zeros(1)}},
        "replay.safetensors": {"type": "numpy", "data": t.memory.state()},
        "queues.safetensors": {"type": "numpy", "data": queues or {"empty": np.zeros(1)}},
    }
    return write_checkpoint(t.out, t.step, files, meta)


def restore_run(t, folder: Path, meta: dict) -> None:
    """Load checkpoint ``folder`` (metadata ``meta``) into a trainer built with its settings."""
    try:
        _restore(t, folder, meta)
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise CheckpointError(f"{folder}: inconsistent checkpoint ({e})") from None


def _restore(t, folder: Path, meta: dict) -> None:
    a = t.agent
    load_state_dict(a.policy, read_tensors(folder / "policy.safetensors"), folder / "policy.safetensors")
    load_state_dict(a.target, read_tensors(folder / "target.safetensors"), folder / "target.safetensors")
    a.target_changed()
    state: dict = {}
    for key, v in read_tensors(folder / "optimizer.safetensors").items():
        if key != "empty":
            i, name = key.split(".", 1)
            state.setdefault(int(i), {})[name] = v
    a.load_optimizer_state({"state": state, "param_groups": meta["optimizer_groups"]})
    t.memory.load_state(read_arrays(folder / "replay.safetensors"))
    t.rng.bit_generator.state = meta["rng"]["act"]
    t.env_rng.bit_generator.state = meta["rng"]["env"]
    t.memory.rng.bit_generator.state = meta["rng"]["replay"]
    a.updates = int(meta["updates"])
    t.step, t.episodes = int(meta["step"]), int(meta["episodes"])
    t.last_loss = float(meta["last_loss"])
    t.best_score = meta.get("best_score")
    t.recent_returns.extend(meta["recent_returns"])
    t.log_rows = [dict(r) for r in meta["log_rows"]]
    queues = read_arrays(folder / "queues.safetensors")
    if len(meta["envs"]) != len(t.slots):
        raise CheckpointError(f"{folder}: {len(meta['envs'])} envs recorded, config has {len(t.slots)}")
    for i, (s, rec) in enumerate(zip(t.slots, meta["envs"])):
        queue = []
        for j in range(meta["queue_lengths"][i]):
            act, r, g, *expert = queues[f"q{i}.{j}.arg"]  # no label in checkpoints from before them
            queue.append((queues[f"q{i}.{j}.obs"], int(act), float(r), float(g), int(expert[0]) if expert else -1))
        s.restore(rec, queue)
