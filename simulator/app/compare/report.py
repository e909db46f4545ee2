"""report.md and the self-contained report.html, rendered from one list of blocks so the two
always say the same thing. Figures are also written to ``DIR/figures/`` (the Markdown links them,
the HTML embeds them as base64 PNG)."""

from __future__ import annotations

import base64
import html
import shlex
from dataclasses import dataclass, field
from pathlib import Path

from simulator import atomic as files
from simulator.app.compare import display, figures
from simulator.app.compare.stats import best_planners
from simulator.metrics import HEADLINE


@dataclass
class Cell:
    text: str
    best: bool = False
    mark: str = "★"


@dataclass
class Table:
    header: list[str]
    rows: list[list[Cell]]


@dataclass
class Image:
    name: str  # file name under figures/
    alt: str
    png: bytes


@dataclass
class Block:
    kind: str  # "h1", "h2", "h3", "p", "table", "images"
    text: str = ""
    table: Table | None = None
    images: list[Image] = field(default_factory=list)


def _ci(metric: str, d: dict) -> str:
    if d["mean"] is None:
        return "failed"
    text = display.fmt(metric, d["mean"])
    if d["ci_low"] is not None:
        text += f" [{display.fmt(metric, d['ci_low'])}, {display.fmt(metric, d['ci_high'])}]"
    return text


def headline_table(summary: list[dict], scenario: str, planners: list[str]) -> Table:
    rows = []
    by = {s["planner"]: s for s in summary if s["scenario"] == scenario}
    best = {m: best_planners(summary, scenario, m) for m in HEADLINE}
    for pl in planners:
        s = by[pl]
        row = [Cell(pl), Cell(f"{s['n_ok']}/{s['n_episodes']}" + (f" ({s['n_failed']} failed)" if s["n_failed"] else ""))]
        for m in HEADLINE:
            d = s["metrics"][m]
            if m == "depleted":
                text = "failed" if d["mean"] is None else f"{round(d['mean'] * d['n'])}/{d['n']}"
            else:
                text = _ci(m, d)
            row.append(Cell(text, pl in best[m]))
        rows.append(row)
    return Table(["planner", "ok episodes", *(display.label(m) for m in HEADLINE)], rows)


def _signed(metric: str, v: float | None) -> str:
    if v is None:
        return "–"
    text = display.fmt(metric, v, None if metric != "depleted" else 2)
    return text if text.startswith("-") else "+" + text


def paired_table(paired: list[dict], scenario: str) -> Table:
    rows = []
    for p in paired:
        if p["scenario"] != scenario:
            continue
        m = p["metric"]
        if p["n_pairs"] == 0:
            rows.append([Cell(p["planner"]), Cell(display.label(m)), Cell("no paired seeds (failed episodes)"), Cell("–"), Cell("–"), Cell("0")])
            continue
        diff = _signed(m, p["mean_diff"])
        if p["ci_low"] is not None:
            diff += f" [{_signed(m, p['ci_low'])}, {_signed(m, p['ci_high'])}]"
        poi = f"{p['prob_improvement']:.2f}"
        if p["poi_ci_low"] is not None:
            poi += f" [{p['poi_ci_low']:.2f}, {p['poi_ci_high']:.2f}]"
        significant = p["ci_low"] is not None and (p["ci_low"] > 0 or p["ci_high"] < 0)
        rows.append([
            Cell(p["planner"]), Cell(f"{display.label(m)} ({p['better']} is better)"), Cell(diff, significant, "†"),
            Cell(poi), Cell(f"{p['wins']}/{p['ties']}/{p['losses']}"), Cell(str(p["n_pairs"])),
        ])
    return Table(["planner", "metric", "mean difference [95% CI]", "P(improvement) [95% CI]", "wins/ties/losses", "pairs"], rows)


def failures_table(records: list[dict]) -> Table | None:
    grouped: dict[tuple[str, str, str], list[int]] = {}
    for r in records:
        if r["status"] != "ok":
            grouped.setdefault((r["scenario"], r["planner"], r["error"] or "unknown error"), []).append(r["seed"])
    if not grouped:
        return None
    rows = [[Cell(sc), Cell(pl), Cell(", ".join(map(str, seeds))), Cell(err)] for (sc, pl, err), seeds in grouped.items()]
    return Table(["scenario", "planner", "seeds", "error"], rows)


def reproduce_command(plan_info: dict, reference: str) -> str:
    files = " ".join(shlex.quote(s["file"]) for s in plan_info["scenarios"])
    return (f"collector-sim compare {files} --planners {','.join(plan_info['planners'])} "
            f"--seeds {plan_info['n_seeds']} --reference {reference} --out DIR")


def build_blocks(records: list[dict], document: dict, trajectories: dict[tuple[str, str], bytes]) -> list[Block]:
    info, reference = document["sweep"], document["reference"]
    summary, paired = document["summary"], document["paired"]
    scenarios = [s["name"] for s in info["scenarios"]]
    planners = info["planners"]
    n_failed = sum(r["status"] != "ok" for r in records)
    b = [Block("h1", "Planner comparison")]
    b.append(Block("p", (
        f"{len(scenarios)} scenario(s) ({', '.join(scenarios)}) x {len(planners)} planner(s) ({', '.join(planners)}) x "
        f"{info['n_seeds']} paired seeds = {len(records)} episodes, {n_failed} failed. Every planner ran the same "
        f"seeds: episode i of a scenario uses seed scenario.seed + i. Reproduce: `{reproduce_command(info, reference)}`."
    )))
    b.append(Block("p", (
        "Cells: mean over the successful episodes and, in brackets, its 95% bootstrap confidence interval "
        "(scipy.stats.bootstrap, BCa, 9999 resamples, fixed seed). ★ marks the best mean in the scenario. "
        "Depletion failures count episodes that ended with an empty battery away from a safe spot. "
        "Medians and interquartile means are in summary.csv / summary.json; every episode is in results.csv."
    )))
    b.append(Block("h2", "Headline"))
    for sc in scenarios:
        b.append(Block("h3", sc))
        b.append(Block("table", table=headline_table(summary, sc, planners)))
    b.append(Block("h2", f"Paired differences against {reference}"))
    b.append(Block("p", (
        f"Per seed, planner minus {reference} on the same seed, over the seeds where both succeeded. "
        "Mean difference with its 95% bootstrap CI († and bold: the CI excludes 0); P(improvement) is the share of seeds on "
        f"which the planner beats {reference} (ties count 1/2), with its Wilson score interval; Wilcoxon signed-rank p-values "
        "are in summary.json."
    )))
    for sc in scenarios:
        b.append(Block("h3", sc))
        t = paired_table(paired, sc)
        b.append(Block("table", table=t) if t.rows else Block("p", "Only the reference planner ran here."))
    ft = failures_table(records)
    if ft:
        b.append(Block("h2", "Failed episodes"))
        b.append(Block("p", "These episodes are left out of the statistics above; their errors are in results.csv."))
        b.append(Block("table", table=ft))
    b.append(Block("h2", "Metrics with confidence intervals"))
    b.append(Block("images", images=[
        Image(f"metric-{m}.png", f"{display.label(m)} per planner and scenario", figures.metric_bars(summary, scenarios, planners, m))
        for m in HEADLINE
    ]))
    seed0 = {s["name"]: s["seeds"][0] for s in info["scenarios"]}
    for sc in scenarios:
        b.append(Block("h2", f"Scenario {sc}"))
        b.append(Block("h3", f"Trajectories (seed {seed0[sc]})"))
        shown = [Image(f"trajectory-{sc}-{pl}.png".replace("/", "_"), f"{sc}: {pl} trajectory", trajectories[(sc, pl)])
                 for pl in planners if (sc, pl) in trajectories]
        missing = [pl for pl in planners if (sc, pl) not in trajectories]
        if shown:
            b.append(Block("images", images=shown))
        if missing:
            b.append(Block("p", f"No trajectory for {', '.join(missing)}: the episode on seed {seed0[sc]} failed."))
        b.append(Block("h3", "Buffered data over time"))
        b.append(Block("images", images=[Image(f"buffered-{sc}.png".replace("/", "_"), f"{sc}: buffered data over time", figures.buffered_over_time(records, sc, planners))]))
        b.append(Block("h3", "Visits per relay"))
        b.append(Block("images", images=[Image(f"visits-{sc}.png".replace("/", "_"), f"{sc}: visits per relay", figures.visits_per_relay(records, sc, planners))]))
    return b


# --- rendering ---------------------------------------------------------------------------------


def _md_cell(c: Cell) -> str:
    text = c.text.replace("|", "\\|").replace("\n", " ")
    return f"**{text}** {c.mark}" if c.best else text


def to_markdown(blocks: list[Block]) -> str:
    out = []
    for blk in blocks:
        if blk.kind in ("h1", "h2", "h3"):
            out.append("#" * int(blk.kind[1]) + " " + blk.text)
        elif blk.kind == "p":
            out.append(blk.text)
        elif blk.kind == "table":
            t = blk.table
            out.append("\n".join([
                "| " + " | ".join(t.header) + " |",
                "|" + "|".join("---" for _ in t.header) + "|",
                *("| " + " | ".join(_md_cell(c) for c in row) + " |" for row in t.rows),
            ]))
        elif blk.kind == "images":
            out.append("\n".join(f"![{img.alt}](figures/{img.name})" for img in blk.images))
    return "\n\n".join(out) + "\n"


CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}td.best{font-weight:bold;background:#e8f5e9}td.sig{font-weight:bold}
.imgs{display:flex;flex-wrap:wrap;gap:1em}.imgs img{max-width:100%;height:auto}code{background:#f5f5f5;padding:0 .2em}"""


def _inline(text: str) -> str:
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def to_html(blocks: list[Block]) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           "<title>Planner comparison</title>", f"<style>{CSS}</style></head><body>"]
    for blk in blocks:
        if blk.kind in ("h1", "h2", "h3"):
            out.append(f"<{blk.kind}>{html.escape(blk.text)}</{blk.kind}>")
        elif blk.kind == "p":
            out.append(f"<p>{_inline(blk.text)}</p>")
        elif blk.kind == "table":
            t = blk.table
            head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
            body = "".join(
                "<tr>" + "".join(
                    f'<td class="{"best" if c.mark == "★" else "sig"}">{html.escape(c.text)} {c.mark}</td>' if c.best else f"<td>{html.escape(c.text)}</td>" for c in row
                ) + "</tr>"
                for row in t.rows
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif blk.kind == "images":
            imgs = "".join(
                f'<img alt="{html.escape(img.alt)}" src="data:image/png;base64,{base64.b64encode(img.png).decode()}">'
                for img in blk.images
            )
            out.append(f'<div class="imgs">{imgs}</div>')
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_report(out: Path, records: list[dict], document: dict, trajectories: dict[tuple[str, str], bytes]) -> list[Path]:
    out = Path(out)
    blocks = build_blocks(records, document, trajectories)
    for blk in blocks:
        for img in blk.images:
            files.write_bytes(out / "figures" / img.name, img.png)
    files.write_text(out / "report.md", to_markdown(blocks))
    files.write_text(out / "report.html", to_html(blocks))
    return [out / "report.md", out / "report.html"]


def load_trajectories(out: Path, records: list[dict]) -> dict[tuple[str, str], bytes]:
    found = {}
    for r in records:
        name = r.get("trajectory")
        if r["status"] == "ok" and name and (r["scenario"], r["planner"]) not in found:
            p = Path(out) / "episodes" / name
            if p.is_file():
                found[(r["scenario"], r["planner"])] = p.read_bytes()
    return found

