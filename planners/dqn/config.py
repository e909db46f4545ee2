"""The defaults of a DQN run, in one place: the learner's (``DQNConfig``) and the run's (``RunSpec``).

``collector-sim train`` reads its option defaults from here and the envs their reward defaults, so
a documented training command means the same thing everywhere. The values are the ones the shipped
models were trained with (their ``planners/dqn/models/*.json`` record them). This module imports
no torch, so the console script can read the defaults without loading it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


def default_reward(kind: str) -> str:
    """The reward a run trains on when none is given: the paper's for the four-move DQN, the
    efficiency reward for the target-picking variant (docs/dqn.md, "Rewards")."""
    return "paper" if kind == "moves" else "efficiency"


BOOTSTRAPS = ("max", "expert")
BEHAVIOURS = ("greedy", "expert")


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)  # JSON true/false are no numbers


def check_deviate_margin(m):
    """``deviate_margin`` as given, if it is None or a number in [0, 100]; else ValueError."""
    if m is not None and not (_number(m) and 0 <= m <= 100):
        raise ValueError(f"deviate_margin: must be in [0, 100] or null, got {m!r}")
    return m


def check_macro_switch(h):
    """``macro_switch`` as given, if it is None or a number in (0, 1); else ValueError."""
    if h is not None and not (_number(h) and 0 < h < 1):
        raise ValueError(f"macro_switch: must be a number in (0, 1) or null, got {h!r}")
    return h


@dataclass
class DQNConfig:
    """Every learner default, read by ``collector-sim train``; the values the shipped models used."""

    hidden: tuple[int, ...] = (128, 128)
    dueling: bool = False
    double: bool = True
    gamma: float = 0.99  # per-step discount (four-move DQN)
    lr: float = 3e-4
    batch: int = 64  # G
    memory: int = 100_000  # H
    target_every: int = 1000  # U, in gradient updates
    train_every: int = 2  # env steps (summed over envs) per gradient update
    learning_starts: int = 2000
    n_step: int = 3
    grad_clip: float = 10.0
    huber_delta: float = 1.0
    eps_start: float = 1.0
    eps_decay: float = 0.995  # per episode
    eps_expt: float = 0.02  # below this the policy stops exploring (epsilon becomes 0)
    expert_margin: float = 0.0  # lambda_E: weight of the large-margin loss towards lookahead's pick (plans encoding); 0: none
    margin: float = 0.8  # l(a_E, a): how far every other action's Q must stay below the expert's
    # "max": bootstrap on the best next action (Q-learning); "expert": on lookahead's next action, so
    # Q evaluates the expert's policy (no max, no overestimation) and acting on it improves on the expert
    bootstrap: str = "max"
    behaviour: str = "greedy"  # training actions: "greedy" on Q, or "expert" (lookahead's action); epsilon explores around either
    # acting: leave lookahead's action only for one whose Q is more than this above it; None: the plain argmax
    deviate_margin: float | None = None
    envs: int = 4
    threads: int = 1
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.bootstrap not in BOOTSTRAPS:
            raise ValueError(f"bootstrap: must be one of {BOOTSTRAPS}, got {self.bootstrap!r}")
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour: must be one of {BEHAVIOURS}, got {self.behaviour!r}")
        check_deviate_margin(self.deviate_margin)

    @property
    def labelled(self) -> bool:
        """Does this run need lookahead's action in every state (the margin loss, or an expert
        bootstrap or behaviour)?"""
        return self.expert_margin > 0 or self.bootstrap == "expert" or self.behaviour == "expert"

    def to_json(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_json(cls, d: dict) -> DQNConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"config: unknown field(s) {sorted(unknown)}")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(int(h) for h in d["hidden"])
        return cls(**d)


@dataclass
class RunSpec:
    """Every run default (worlds, reward, schedule), read by ``collector-sim train`` and the envs."""

    kind: str = "targets"  # "moves" (four-move DQN), "targets" (target-picking) or "map-moves" (dqn-map)
    scenarios: list[str] = field(default_factory=list)  # training worlds, unless random_worlds
    random_worlds: bool = True
    window_s: float | None = 4 * 3600.0
    end_window_p: float = 0.3  # share of training windows ending at the horizon (where leftovers cost)
    reward: str = ""  # "paper" or "efficiency"; "" (not given): default_reward(kind)
    energy_price: float = 0.01  # per move-slot of energy, in buffer-fulls of data
    drop_penalty: float = 1.0  # per buffer-full of dropped data
    slot_gamma: float = 0.999  # per-slot discount of the target env
    steps: int = 100_000
    seed: int = 0
    eval_every: int = 20_000
    eval_scenarios: list[str] = field(default_factory=list)
    eval_seeds: list[int] = field(default_factory=lambda: [101])
    eval_window_s: float | None = None  # None: whole horizon
    eval_worlds: int = 0  # also evaluate (and select "best") on the first N worlds of eval_family
    eval_family: str = "validation"  # planners.dqn.worlds.world_family
    checkpoint_every: int = 20_000
    world_episodes: int = 3
    hover: bool | None = True  # random worlds allow hover (True), never (False) or draw it per world (None)
    encoding: str = ""  # the encoding of a targets or moves model (planners.dqn.encodings); "" the kind's own
    price_share: float = 0.5  # the "relative" reward's energy price, a share of lookahead's foreseen bits/J
    macro_switch: float | None = None  # dqn-target: a macro ends once lookahead values it below (1 - this) of its best; None: never

    def __post_init__(self) -> None:
        if not self.reward:
            self.reward = default_reward(self.kind)
        if check_macro_switch(self.macro_switch) is not None and self.kind != "targets":
            raise ValueError(f"macro_switch: only for the target-picking kind, not {self.kind!r}")

    def to_json(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"run spec: unknown field(s) {sorted(unknown)}")
        return cls(**d)
