"""The greedy slot on diurnal.yaml in instructions, against a bare SimPy timeout counted the same way.

valgrind's callgrind counts instructions, not seconds: the same count run after run, whatever
else the machine is doing (with address randomisation turned off by ``setarch -R`` where it
exists). Each count covers one call only: a child process makes that call through ``eval`` and
callgrind collects inside ``builtin_eval`` alone, so imports and set-up are not counted. The
model's count is a warm episode: one episode runs before it, so the per-layout tables are already
made, as in a sweep. The bare count is N SimPy timeouts.

Instructions and time disagree on this code. A slot runs far more code and touches far more data
per instruction than a bare timeout does, so the floor is measured in time, by
bench/sim_speed.py. This bench is the steady companion for telling one change from another on a
noisy machine.

Prints one JSON line:

  instructions_per_slot        callgrind's Ir over the measured episode, divided by its slots
  instructions_per_bare_event  Ir of the bare loop, divided by its timeouts
  slot_cost_in_bare_instructions  their ratio
  estimated_cycles_per_slot    with --cache: Ir + 10 x L1 misses + 100 x LL misses (its cache model)

Usage: python bench/slot_instructions.py [--hours H] [--bare-events N] [--cache]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def child(kind: str, hours: float, bare_events: int) -> None:
    """Make the counted call (inside ``eval``) and print how many slots or timeouts it ran."""
    sys.path.insert(0, str(ROOT))
    import simpy

    from planners import make_planner
    from simulator.model import Simulation
    from simulator.scenario import load_scenario

    if kind == "bare":
        env = simpy.Environment()

        def ticker():
            for _ in range(bare_events):
                yield env.timeout(1)

        env.process(ticker())
        eval("env.run()", {"env": env})
        print(bare_events)
        return
    scenario = load_scenario(ROOT / "scenarios/diurnal.yaml")
    scenario = scenario.model_copy(update={"horizon_s": min(scenario.horizon_s, hours * 3600.0)})
    Simulation(scenario, make_planner("greedy"), record=True).run()  # warm: the layout's tables made
    sim = Simulation(scenario, make_planner("greedy"), record=True)
    eval("(sim.run(), sim.trace.column('x'))", {"sim": sim})  # as collector-sim run: the trace read
    print(sim.slots)


def counted(kind: str, hours: float, bare_events: int, cache: bool) -> tuple[dict[str, int], int]:
    """callgrind's event totals for the child's counted call, and its slots (or timeouts)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        command = ["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=builtin_eval*",
                   f"--callgrind-out-file={out}", *(["--cache-sim=yes"] if cache else []),
                   sys.executable, str(Path(__file__).resolve()), "--child", kind,
                   "--hours", str(hours), "--bare-events", str(bare_events)]
        if shutil.which("setarch"):
            command = ["setarch", "-R", *command]
        done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"})
        if done.returncode != 0:
            raise SystemExit(f"slot_instructions: the counted run failed:\n{done.stderr[-2000:]}")
        events = totals = None
        for line in out.read_text().splitlines():
            if line.startswith("events:"):
                events = line.split()[1:]
            elif line.startswith(("summary:", "totals:")):
                totals = [int(v) for v in line.split()[1:]]
        if events is None or totals is None:
            raise SystemExit(f"slot_instructions: no event totals in callgrind's output {out}")
        return dict(zip(events, totals)), int(done.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0, help="simulated hours of diurnal.yaml (at most its day)")
    ap.add_argument("--bare-events", type=int, default=200_000, help="timeouts of the bare SimPy loop")
    ap.add_argument("--cache", action="store_true", help="also run callgrind's cache model (slower)")
    ap.add_argument("--child", choices=("model", "bare"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not 0 < args.hours <= 24 or args.bare_events < 1000:
        ap.error("--hours must be in (0, 24] and --bare-events at least 1000")
    if args.child:
        child(args.child, args.hours, args.bare_events)
        return
    if shutil.which("valgrind") is None:
        raise SystemExit("slot_instructions: valgrind is not installed (apt-get install -y valgrind)")
    model, slots = counted("model", args.hours, args.bare_events, args.cache)
    bare, events = counted("bare", args.hours, args.bare_events, False)
    per_slot, per_bare = model["Ir"] / slots, bare["Ir"] / events
    result = {
        "slots": slots,
        "instructions_per_slot": round(per_slot, 1),
        "instructions_per_bare_event": round(per_bare, 1),
        "slot_cost_in_bare_instructions": round(per_slot / per_bare, 3),
    }
    if args.cache:
        l1 = sum(model.get(e, 0) for e in ("I1mr", "D1mr", "D1mw"))
        ll = sum(model.get(e, 0) for e in ("ILmr", "DLmr", "DLmw"))
        result["estimated_cycles_per_slot"] = round((model["Ir"] + 10 * l1 + 100 * ll) / slots, 1)
    print(f"greedy slot on diurnal  {per_slot:10,.0f} instructions")
    print(f"bare SimPy timeout      {per_bare:10,.0f} instructions")
    print(f"slot / bare             {per_slot / per_bare:10.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
