"""``collector-sim train``: train the DQN (four moves or target-picking) with progress, evaluation,
CSV log, learning curve and resumable checkpoints. Heavy imports wait until the command runs."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer

from planners.dqn.config import BEHAVIOURS, BOOTSTRAPS, DQNConfig, RunSpec, check_macro_switch, default_reward
from planners.dqn.encoding import MOVES_VERSION
from planners.dqn.encoding_plans import PLANS_VERSIONS
from planners.dqn.encodings import encodings_of
from simulator.app.console import err_console, fail, scenario_or_exit
from simulator.scenario_limits import MAX_SEED

KIND_OF = {"dqn": "moves", "dqn-target": "targets", "dqn-map": "map-moves"}
PLANNER_OF = {kind: name for name, kind in KIND_OF.items()}


MAX_LAYERS, MAX_WIDTH = 8, 4096  # a network of at most 8 x 4096^2 weights (0.5 GB)
MAX_EVAL_SEEDS = 1000
MAX_ENVS, MAX_BATCH = 64, 65_536
MAX_PRICE, MAX_LR = 1000.0, 10.0  # finite: an infinite price or step made the loss inf and the run useless


def _hidden(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(h) for h in text.split(","))
    except ValueError:
        widths = ()
    if not widths or any(w <= 0 for w in widths):
        fail(f"--hidden: expected comma-separated positive widths, got {text!r}")
    if len(widths) > MAX_LAYERS or max(widths) > MAX_WIDTH:
        fail(f"--hidden: at most {MAX_LAYERS} layers of at most {MAX_WIDTH} units, got {text!r}")
    return widths


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        fail(f"--eval-seeds: expected comma-separated integers, got {text!r}")
    if not seeds:
        fail("--eval-seeds: give at least one seed")
    if len(seeds) > MAX_EVAL_SEEDS or any(not 0 <= v <= MAX_SEED for v in seeds):
        fail(f"--eval-seeds: at most {MAX_EVAL_SEEDS} seeds, each in 0..{MAX_SEED}, got {text!r}")
    return seeds


_CFG, _RUN = DQNConfig(), RunSpec()  # the one source of every default below
HOVER_RULES = {"always": True, "never": False, "random": None}
HOVER_NAMES = {rule: name for name, rule in HOVER_RULES.items()}


def _widths(values) -> str:
    return ",".join(str(v) for v in values)


def train(
    scenarios: List[Path] = typer.Argument(None, help="scenario files: evaluation worlds (and training worlds without --random-worlds)"),
    steps: Optional[int] = typer.Option(None, "--steps", "-n", min=1, show_default=f"{_RUN.steps}; with --resume: the run's own",
                                        help="env steps in total (over all envs)"),
    seed: int = typer.Option(_RUN.seed, "--seed", "-s", min=0, max=MAX_SEED, help="seed of the whole run"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="run folder"),
    resume: Optional[Path] = typer.Option(None, "--resume", help="continue the run in this folder from its last checkpoint"),
    planner: str = typer.Option(PLANNER_OF[_RUN.kind], "--planner", "-p", help="dqn (four moves), dqn-map (four moves, map observation) or dqn-target"),
    random_worlds: bool = typer.Option(_RUN.random_worlds, "--random-worlds/--scenario-worlds", help="train on random worlds or on the given files"),
    window_h: float = typer.Option((_RUN.window_s or 0.0) / 3600.0, "--window-h", min=0.0, help="training episode window in hours (0: whole horizon)"),
    end_window_p: float = typer.Option(_RUN.end_window_p, "--end-window-p", min=0.0, max=1.0, help="share of training windows that end at the horizon"),
    reward: str = typer.Option("", "--reward", show_default=False, help="paper, efficiency or (dqn-target) relative (default: paper for dqn, efficiency for dqn-target)"),
    price_share: float = typer.Option(_RUN.price_share, "--price-share", min=0.0, max=10.0, help="relative reward: energy priced at this share of lookahead's foreseen bits/J"),
    encoding: str = typer.Option(_RUN.encoding, "--encoding", help="dqn-target: targets-v2, plans-v1 or plans-v2 (default: targets-v2); dqn: moves-v1 or moves-plans-v1 (default: moves-v1)"),
    hover: str = typer.Option(HOVER_NAMES[_RUN.hover], "--hover", help="random worlds: hover always, never or random (drawn per world)"),
    energy_price: float = typer.Option(_RUN.energy_price, "--energy-price", min=0.0, max=MAX_PRICE, help="efficiency reward: price of one move-slot of energy, in buffer-fulls"),
    drop_penalty: float = typer.Option(_RUN.drop_penalty, "--drop-penalty", min=0.0, max=MAX_PRICE, help="efficiency reward: penalty per buffer-full of dropped data"),
    envs: int = typer.Option(_CFG.envs, "--envs", min=1, max=MAX_ENVS, help="envs stepped together"),
    hidden: str = typer.Option(_widths(_CFG.hidden), "--hidden", help="hidden layer widths"),
    dueling: bool = typer.Option(_CFG.dueling, "--dueling/--no-dueling"),
    double: bool = typer.Option(_CFG.double, "--double/--no-double"),
    n_step: int = typer.Option(_CFG.n_step, "--n-step", min=1),
    batch: int = typer.Option(_CFG.batch, "--batch", min=1, max=MAX_BATCH, help="minibatch G"),
    memory: int = typer.Option(_CFG.memory, "--memory", min=1, help="replay memory H (its arrays at most 8 GiB)"),
    target_every: int = typer.Option(_CFG.target_every, "--target-every", min=1, help="U: copy theta to theta' every U updates"),
    train_every: int = typer.Option(_CFG.train_every, "--train-every", min=1, help="env steps per gradient update"),
    lr: float = typer.Option(_CFG.lr, "--lr", min=0.0, max=MAX_LR),
    gamma: float = typer.Option(_CFG.gamma, "--gamma", min=0.0, max=1.0, help="per-step discount (four-move DQN)"),
    slot_gamma: float = typer.Option(_RUN.slot_gamma, "--slot-gamma", min=0.0, max=1.0, help="per-slot discount (target DQN)"),
    eps_start: float = typer.Option(_CFG.eps_start, "--eps-start", min=0.0, max=1.0, help="epsilon at the start"),
    eps_decay: float = typer.Option(_CFG.eps_decay, "--eps-decay", min=0.0, max=1.0, help="epsilon factor per episode"),
    eps_expt: float = typer.Option(_CFG.eps_expt, "--eps-expt", min=0.0, max=1.0, help="stop exploring below this epsilon"),
    expert_margin: float = typer.Option(_CFG.expert_margin, "--expert-margin", min=0.0, max=100.0, help="weight of the margin loss towards lookahead's action (DQfD; dqn, or dqn-target with a plans encoding); 0: none"),
    margin: float = typer.Option(_CFG.margin, "--margin", min=0.0, max=100.0, help="the margin loss's margin l(a_E, a)"),
    macro_switch: Optional[float] = typer.Option(None, "--macro-switch", help="dqn-target: end a macro (a relay trip, or parking) once lookahead values it below (1 - this) of its best plan, in (0, 1) (default: never)"),
    bootstrap: str = typer.Option(_CFG.bootstrap, "--bootstrap", help="TD target: max (Q-learning) or expert (lookahead's next action: Q evaluates the expert, acting on it improves on it)"),
    behaviour: str = typer.Option(_CFG.behaviour, "--behaviour", help="training actions when not exploring: greedy (on Q) or expert (lookahead's)"),
    deviate_margin: Optional[float] = typer.Option(None, "--deviate-margin", min=0.0, max=100.0, help="acting: keep lookahead's action unless another's Q is more than this above it (default: the plain argmax)"),
    learning_starts: int = typer.Option(_CFG.learning_starts, "--learning-starts", min=0),
    eval_every: int = typer.Option(_RUN.eval_every, "--eval-every", min=1),
    eval_seeds: str = typer.Option(_widths(_RUN.eval_seeds), "--eval-seeds", help="comma-separated evaluation seeds"),
    checkpoint_every: int = typer.Option(_RUN.checkpoint_every, "--checkpoint-every", min=1),
) -> None:
    """Train a DQN planner; writes log.csv, learning_curve.png, checkpoints and model.safetensors/.json."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from planners.dqn.checkpoint import CheckpointError
    from planners.dqn.replay import ReplayTooLarge
    from planners.dqn.train import Trainer

    command = ["collector-sim", "train", *sys.argv[2:]] if sys.argv[1:2] == ["train"] else sys.argv[:]
    progress = Progress(
        TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[sps]:>6.0f} steps/s  return {task.fields[ret]:>8}  eps {task.fields[eps]:.3f}  loss {task.fields[loss]:>7}"),
        TimeElapsedColumn(), console=err_console,
    )
    task = None

    def shown(value: float, digits: int) -> str:  # "-" until there is a value (no episode or update yet)
        return "-" if value != value else f"{value:.{digits}f}"

    def tick(d: dict) -> None:
        progress.update(task, completed=d["step"], sps=d["sps"], ret=shown(d["return"], 2), eps=d["epsilon"],
                        loss=shown(d["loss"], 4))

    try:
        if resume is not None:
            trainer = Trainer.resume(resume, on_progress=tick, steps=steps)
        else:
            if out is None:
                fail("--out: give the run folder (or --resume DIR)")
            if (out / "latest.json").exists():
                fail(f"--out {out}: already holds a run; use --resume {out} to continue it")
            if planner not in KIND_OF:
                fail(f"--planner: must be one of {sorted(KIND_OF)}, got {planner!r}")
            if not scenarios and not random_worlds:
                fail("SCENARIO: --scenario-worlds needs at least one scenario file")
            for p in scenarios or []:
                scenario_or_exit(p)
            widths = _hidden(hidden)
            kind = KIND_OF[planner]
            chosen_reward = reward or default_reward(kind)
            rewards = ("paper", "efficiency", "relative") if kind == "targets" else ("paper", "efficiency")
            if chosen_reward not in rewards:
                fail(f"--reward: must be one of {', '.join(rewards)} for --planner {planner}, got {reward!r}")
            readable = encodings_of(kind)
            if encoding and encoding not in readable:
                fail(f"--encoding: {planner} reads one of {', '.join(sorted(readable)) or 'its own encoding only'}, "
                     f"got {encoding!r}")
            if hover not in HOVER_RULES:
                fail(f"--hover: must be one of {', '.join(HOVER_RULES)}, got {hover!r}")
            if macro_switch is not None and kind != "targets":
                fail("--macro-switch: for -p dqn-target only (the relay macros are the target planner's)")
            try:
                check_macro_switch(macro_switch)
            except ValueError:
                fail(f"--macro-switch: must be in (0, 1), got {macro_switch}")
            spec = RunSpec(
                kind=kind, scenarios=[str(p) for p in scenarios or []], random_worlds=random_worlds,
                window_s=window_h * 3600.0 if window_h > 0 else None, end_window_p=end_window_p, reward=chosen_reward, energy_price=energy_price, drop_penalty=drop_penalty, slot_gamma=slot_gamma,
                price_share=price_share, encoding=encoding, hover=HOVER_RULES[hover], macro_switch=macro_switch,
                steps=steps if steps is not None else _RUN.steps, seed=seed, eval_every=eval_every, eval_scenarios=[str(p) for p in scenarios or []],
                eval_seeds=_seeds(eval_seeds), checkpoint_every=checkpoint_every,
            )
            if bootstrap not in BOOTSTRAPS:
                fail(f"--bootstrap: must be one of {', '.join(BOOTSTRAPS)}, got {bootstrap!r}")
            if behaviour not in BEHAVIOURS:
                fail(f"--behaviour: must be one of {', '.join(BEHAVIOURS)}, got {behaviour!r}")
            cfg = DQNConfig(hidden=widths, dueling=dueling, double=double, gamma=gamma, lr=lr, batch=batch,
                            memory=memory, target_every=target_every, train_every=train_every,
                            learning_starts=learning_starts, n_step=n_step, eps_start=eps_start, eps_decay=eps_decay,
                            eps_expt=eps_expt, expert_margin=expert_margin, margin=margin, envs=envs,
                            bootstrap=bootstrap, behaviour=behaviour, deviate_margin=deviate_margin)
            if memory < max(batch, learning_starts):
                fail(f"--memory: {memory} transitions never reach --batch {batch} or --learning-starts "
                     f"{learning_starts}, so no update would run; give at least {max(batch, learning_starts)}")
            uses = ("--expert-margin" if expert_margin > 0 else "--bootstrap expert" if bootstrap == "expert"
                    else "--behaviour expert" if behaviour == "expert" else "--deviate-margin" if deviate_margin is not None else None)
            if uses and kind == "map-moves":
                fail(f"{uses}: dqn-map's env has no expert labels; use -p dqn or -p dqn-target")
            if uses and kind == "targets" and encoding not in PLANS_VERSIONS:
                fail(f"{uses}: dqn-target needs --encoding plans-v2 or plans-v1 (lookahead's pick is read from its features)")
            if deviate_margin is not None and kind == "moves" and readable[encoding or MOVES_VERSION].expert is None:
                fail("--deviate-margin: dqn needs --encoding moves-plans-v1 (lookahead's move is read from its features)")
            out.mkdir(parents=True, exist_ok=True)
            trainer = Trainer(spec, cfg, out, command, on_progress=tick)
    except CheckpointError as e:
        fail(f"--resume: {e}")
    except ReplayTooLarge as e:
        fail(f"--memory: {e}")
    except OSError as e:
        fail(f"cannot use the run folder: {e}")
    with progress:
        task = progress.add_task("train", total=trainer.spec.steps, completed=trainer.step, sps=0.0,
                                 ret="-", eps=1.0, loss="-")
        trainer.run()
    err_console.print(f"wrote {trainer.out / 'model.safetensors'}, {trainer.out / 'model.json'}, "
                      f"{trainer.out / 'log.csv'}, {trainer.out / 'learning_curve.png'}", highlight=False)
    err_console.print("command: " + shlex.join(command), highlight=False)
