"""report.md and the self-contained report.html, rendered from one list of blocks so the two
always say the same thing. Figures are also written to ``DIR/figures/`` (the Markdown links them,
the HTML embeds them as base64 PNG).

One bad figure, table cell or section never costs the rest: it is replaced in the page by
"could not draw: <what>: <Error: message>" and listed in ``Written.problems`` (the command then
exits 1 after writing everything else). A chart with nothing on it is replaced by a sentence
(``figures.Empty``); that is not a problem.
"""

from __future__ import annotations

import base64
import html
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from simulator import atomic as files
from simulator.app.compare import display, figures
from simulator.app.compare.stats import enclose, marked_best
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
    png: bytes | None = None
    note: str = ""  # shown instead when there is no picture (png is None)


@dataclass
class Block:
    kind: str  # "h1", "h2", "h3", "p", "fail" (a could-not-draw note), "table", "images"
    text: str = ""
    table: Table | None = None
    images: list[Image] = field(default_factory=list)


@dataclass
class Written:
    paths: list[Path]
    problems: list[str]  # what could not be drawn, each "what: Error: message"


def why(e: BaseException) -> str:
    text = " ".join(str(e).split())
    text = text if len(text) <= 300 else text[:297] + "..."
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _cell(problems: list[str], where: str, make: Callable[[], Cell]) -> Cell:
    try:
        return make()
    except Exception as e:  # noqa: BLE001 - one cell must not cost the table
        problems.append(f"{where}: {why(e)}")
        return Cell(f"could not draw: {why(e)}")


def _figure(problems: list[str], name: str, alt: str, draw: Callable[[], bytes]) -> Image:
    try:
        return Image(name, alt, draw())
    except figures.Empty as e:
        return Image(name, alt, note=str(e))
    except Exception as e:  # noqa: BLE001 - one figure must not cost the report
        problems.append(f"figures/{name}: {why(e)}")
        return Image(name, alt, note=f"could not draw: {alt} (figures/{name}): {why(e)}")


def headline_table(summary: list[dict], scenario: str, planners: list[str], problems: list[str] | None = None) -> Table:
    problems = [] if problems is None else problems
    rows = []
    by = {s["planner"]: s for s in summary if s["scenario"] == scenario}
    best = {}
    for m in HEADLINE:
        try:
            best[m] = marked_best(summary, scenario, m)
        except Exception as e:  # noqa: BLE001 - no star in that column, the cells still show
            problems.append(f"{scenario} headline, best {display.label(m)}: {why(e)}")
            best[m] = set()
    for pl in planners:
        s = by.get(pl, {})  # a missing row: every cell says "could not draw: KeyError"
        row = [Cell(pl), _cell(problems, f"{scenario} headline, {pl} episodes", lambda: Cell(
            f"{s['n_ok']}/{s['n_episodes']}" + (f" ({s['n_failed']} failed)" if s["n_failed"] else "")))]
        for m in HEADLINE:
            text = display.count if m == "depleted" else (lambda d, m=m: display.with_ci(m, d))
            # "failed" when no episode succeeded; "–" when they did but have no value (no latency without a delivery)
            row.append(_cell(problems, f"{scenario} headline, {pl} {display.label(m)}", lambda: Cell(
                "–" if s["n_ok"] and not s["metrics"][m]["n"] else text(s["metrics"][m]), pl in best[m])))
        rows.append(row)
    return Table(["planner", "ok episodes", *(display.label(m) for m in HEADLINE)], rows)


def _paired_row(p: dict) -> list[Cell]:
    m = p["metric"]
    if p["n_pairs"] == 0:
        return [Cell(p["planner"]), Cell(display.label(m)), Cell("no paired seeds with a value"), Cell("–"), Cell("–"), Cell("0")]
    lo, hi = enclose(p["ci_low"], p["ci_high"], p["mean_diff"])
    significant = display.finite(lo) and display.finite(hi) and (lo > 0 or hi < 0)
    diff, poi = display.diff_with_ci(m, p), display.share_with_ci(p)
    return [Cell(p["planner"]), Cell(f"{display.label(m)} ({p['better']} is better)"), Cell(diff, significant, "†"),
            Cell(poi), Cell(f"{p['wins']}/{p['ties']}/{p['losses']}"), Cell(str(p["n_pairs"]))]


def paired_table(paired: list[dict], scenario: str, problems: list[str] | None = None) -> Table:
    problems = [] if problems is None else problems
    header = ["planner", "metric", "mean difference [95% CI]", "P(improvement) [95% CI]", "wins/ties/losses", "pairs"]
    rows = []
    for p in paired:
        if p["scenario"] != scenario:
            continue
        try:
            rows.append(_paired_row(p))
        except Exception as e:  # noqa: BLE001 - one row must not cost the table
            problems.append(f"{scenario} paired, {p.get('planner')} {p.get('metric')}: {why(e)}")
            rows.append([Cell(str(p.get("planner"))), Cell(display.label(str(p.get("metric")))),
                         *(Cell(f"could not draw: {why(e)}") for _ in header[2:])])
    return Table(header, rows)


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


def _intro(records: list[dict], document: dict, problems: list[str]) -> list[Block]:
    info, reference = document["sweep"], document["reference"]
    scenarios, planners = [s["name"] for s in info["scenarios"]], info["planners"]
    n_failed = sum(r["status"] != "ok" for r in records)
    return [Block("p", (
        f"{len(scenarios)} scenario(s) ({', '.join(scenarios)}) x {len(planners)} planner(s) ({', '.join(planners)}) x "
        f"{info['n_seeds']} paired seeds = {len(records)} episodes, {n_failed} failed. Every planner ran the same "
        f"seeds: episode i of a scenario uses seed scenario.seed + i. Reproduce: `{reproduce_command(info, reference)}`."
    )), Block("p", (
        "Cells: mean over the successful episodes and, in brackets, its 95% bootstrap confidence interval "
        "(scipy.stats.bootstrap, BCa, 9999 resamples, fixed seed). ★ marks the best mean in the scenario, where it "
        "singles planners out (no star when every planner has the same mean). "
        "Depletion failures count episodes that ended with an empty battery away from a safe spot. "
        "Medians and interquartile means are in summary.csv / summary.json; every episode is in results.csv."
    ))]


def _headline(records: list[dict], document: dict, problems: list[str]) -> list[Block]:
    b = [Block("h2", "Headline")]
    for sc in _scenarios(document):
        b += [Block("h3", sc), Block("table", table=headline_table(document["summary"], sc, document["sweep"]["planners"], problems))]
    return b


def _paired(records: list[dict], document: dict, problems: list[str]) -> list[Block]:
    reference = document["reference"]
    b = [Block("h2", f"Paired differences against {reference}"), Block("p", (
        f"Per seed, planner minus {reference} on the same seed, over the seeds where both succeeded. "
        "Mean difference with its 95% bootstrap CI († and bold: the CI excludes 0); P(improvement) is the share of seeds on "
        f"which the planner beats {reference} (ties count 1/2), with its Wilson score interval; Wilcoxon signed-rank p-values "
        "are in summary.json."
    ))]
    for sc in _scenarios(document):
        t = paired_table(document["paired"], sc, problems)
        b += [Block("h3", sc), Block("table", table=t) if t.rows else Block("p", "Only the reference planner ran here.")]
    return b


def _failures(records: list[dict], document: dict, problems: list[str]) -> list[Block]:
    ft = failures_table(records)
    if not ft:
        return []
    return [Block("h2", "Failed episodes"),
            Block("p", "These episodes are left out of the statistics above; their errors are in results.csv."),
            Block("table", table=ft)]


def _metric_charts(records: list[dict], document: dict, problems: list[str]) -> list[Block]:
    summary, scenarios, planners = document["summary"], _scenarios(document), document["sweep"]["planners"]
    return [Block("h2", "Metrics with confidence intervals"), Block("images", images=[
        _figure(problems, f"metric-{m}.png", f"{display.label(m)} per planner and scenario",
                lambda m=m: figures.metric_bars(summary, scenarios, planners, m))
        for m in HEADLINE
    ])]


def _scenario(sc: str, records: list[dict], document: dict, trajectories: dict, problems: list[str]) -> list[Block]:
    planners = document["sweep"]["planners"]
    seed0 = next(s["seeds"][0] for s in document["sweep"]["scenarios"] if s["name"] == sc)
    safe = sc.replace("/", "_")
    b = [Block("h2", f"Scenario {sc}"), Block("h3", f"Trajectories (seed {seed0})")]
    shown = [Image(f"trajectory-{safe}-{pl}.png".replace("/", "_"), f"{sc}: {pl} trajectory", trajectories[(sc, pl)])
             for pl in planners if (sc, pl) in trajectories]
    missing = [pl for pl in planners if (sc, pl) not in trajectories]
    if shown:
        b.append(Block("images", images=shown))
    if missing:
        b.append(Block("p", f"No trajectory for {', '.join(missing)}: the episode on seed {seed0} failed."))
    links = " · ".join(f"[{r['planner']}](episodes/{r['replay']})" for r in records
                       if r["scenario"] == sc and r["seed"] == seed0 and r.get("replay"))
    if links:  # records come in the plan's order: planners as in the tables
        b.append(Block("p", f"Replays of seed {seed0} (open in a browser): {links}"))
    b.append(Block("h3", "Buffered data over time"))
    b.append(Block("images", images=[_figure(problems, f"buffered-{safe}.png", f"{sc}: buffered data over time",
                                             lambda: figures.buffered_over_time(records, sc, planners))]))
    b.append(Block("h3", "Visits per relay"))
    b.append(Block("images", images=[_figure(problems, f"visits-{safe}.png", f"{sc}: visits per relay",
                                             lambda: figures.visits_per_relay(records, sc, planners))]))
    return b


def _scenarios(document: dict) -> list[str]:
    return [s["name"] for s in document["sweep"]["scenarios"]]


def build_blocks(records: list[dict], document: dict, trajectories: dict[tuple[str, str], bytes],
                 problems: list[str] | None = None) -> list[Block]:
    """The report's blocks; anything that could not be drawn is a "fail" note in its place and a
    line in ``problems``."""
    problems = [] if problems is None else problems
    b = [Block("h1", "Planner comparison")]

    def section(title: str, make: Callable[[], list[Block]]) -> None:
        before = len(problems)
        try:
            b.extend(make())
        except Exception as e:  # noqa: BLE001 - one section must not cost the report
            del problems[before:]  # its cells' notes are not in the page: the section's note is
            problems.append(f"{title}: {why(e)}")
            b.append(Block("fail", f"could not draw: {title}: {why(e)}"))

    for title, make in (("introduction", _intro), ("headline tables", _headline), ("paired differences", _paired),
                        ("failed episodes", _failures), ("metric charts", _metric_charts)):
        section(title, lambda make=make: make(records, document, problems))
    try:
        scenarios = _scenarios(document)
    except Exception as e:  # noqa: BLE001
        scenarios = []
        problems.append(f"scenario sections: {why(e)}")
        b.append(Block("fail", f"could not draw: scenario sections: {why(e)}"))
    for sc in scenarios:
        section(f"scenario {sc}", lambda sc=sc: _scenario(sc, records, document, trajectories, problems))
    return b


# --- rendering ---------------------------------------------------------------------------------


def _md_cell(c: Cell) -> str:
    text = c.text.replace("|", "\\|").replace("\n", " ")
    return f"**{text}** {c.mark}" if c.best else text


def _md_images(images: list[Image]) -> str:
    out = ""
    for i, img in enumerate(images):
        if i:  # pictures side by side; a note stands in its own paragraph
            out += "\n" if img.png is not None and images[i - 1].png is not None else "\n\n"
        out += f"![{img.alt}](figures/{img.name})" if img.png is not None else img.note
    return out


def _md_block(blk: Block) -> str:
    if blk.kind in ("h1", "h2", "h3"):
        return "#" * int(blk.kind[1]) + " " + blk.text
    if blk.kind in ("p", "fail"):
        return blk.text
    if blk.kind == "table":
        t = blk.table
        return "\n".join([
            "| " + " | ".join(t.header) + " |",
            "|" + "|".join("---" for _ in t.header) + "|",
            *("| " + " | ".join(_md_cell(c) for c in row) + " |" for row in t.rows),
        ])
    if blk.kind == "images":
        return _md_images(blk.images)
    raise ValueError(f"unknown block kind {blk.kind!r}")


def _render(blocks: list[Block], one: Callable[[Block], str], fail: Callable[[str], str], problems: list[str] | None) -> list[str]:
    out = []
    for blk in blocks:
        try:
            out.append(one(blk))
        except Exception as e:  # noqa: BLE001 - one block must not cost the page
            if problems is not None:
                problems.append(f"{blk.kind} block {blk.text[:40]!r}: {why(e)}")
            out.append(fail(f"could not draw: {blk.kind} block: {why(e)}"))
    return out


def to_markdown(blocks: list[Block], problems: list[str] | None = None) -> str:
    return "\n\n".join(_render(blocks, _md_block, str, problems)) + "\n"


CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}td.best{font-weight:bold;background:#e8f5e9}td.sig{font-weight:bold}
.ci{white-space:nowrap}.fail{color:#b71c1c}.note{font-style:italic;max-width:40em}
.imgs{display:flex;flex-wrap:wrap;gap:1em}.imgs img{max-width:100%;height:auto}code{background:#f5f5f5;padding:0 .2em}"""

_BRACKET = re.compile(r"\[[^\[\]]*\]")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")


def _inline(text: str) -> str:
    """`code` and [text](relative link) of the markdown, in HTML (escaped first: nothing injects)."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else _LINK.sub(r'<a href="\2">\1</a>', p) for i, p in enumerate(parts))


def _td(c: Cell) -> str:
    # A CI bracket stays on one line in a narrow column (the cell may still break before it).
    text = _BRACKET.sub(lambda m: f'<span class="ci">{m.group()}</span>', html.escape(c.text))
    if c.text.startswith("could not draw"):
        return f'<td class="fail">{text}</td>'
    return f'<td class="{"best" if c.mark == "★" else "sig"}">{text} {c.mark}</td>' if c.best else f"<td>{text}</td>"


def _html_image(img: Image) -> str:
    if img.png is None:
        kind = "fail" if img.note.startswith("could not draw") else "note"
        return f'<p class="{kind}">{html.escape(img.note)}</p>'
    return f'<img alt="{html.escape(img.alt)}" src="data:image/png;base64,{base64.b64encode(img.png).decode()}">'


def _html_block(blk: Block) -> str:
    if blk.kind in ("h1", "h2", "h3"):
        return f"<{blk.kind}>{html.escape(blk.text)}</{blk.kind}>"
    if blk.kind == "p":
        return f"<p>{_inline(blk.text)}</p>"
    if blk.kind == "fail":
        return f'<p class="fail">{html.escape(blk.text)}</p>'
    if blk.kind == "table":
        t = blk.table
        head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
        body = "".join("<tr>" + "".join(_td(c) for c in row) + "</tr>" for row in t.rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    if blk.kind == "images":
        return f'<div class="imgs">{"".join(_html_image(img) for img in blk.images)}</div>'
    raise ValueError(f"unknown block kind {blk.kind!r}")


def to_html(blocks: list[Block], problems: list[str] | None = None) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           "<title>Planner comparison</title>", f"<style>{CSS}</style></head><body>"]
    out += _render(blocks, _html_block, lambda t: f'<p class="fail">{html.escape(t)}</p>', problems)
    out.append("</body></html>")
    return "\n".join(out) + "\n"


FIGURE_KINDS = ("metric-", "trajectory-", "buffered-", "visits-")  # the names the report gives its PNGs


def write_report(out: Path, records: list[dict], document: dict, trajectories: dict[tuple[str, str], bytes]) -> Written:
    """Figures, report.md and report.html. Whatever could not be drawn is noted in the page and
    listed in ``problems``; only an OSError (the folder cannot be written) stops it."""
    out = Path(out)
    problems: list[str] = []
    blocks = build_blocks(records, document, trajectories, problems)
    drawn = set()
    for blk in blocks:
        for img in blk.images:
            if img.png is not None:
                files.write_bytes(out / "figures" / img.name, img.png)
                drawn.add(img.name)
    # No stale picture from an earlier report beside this one: one not drawn this time, or of a
    # planner or scenario a resumed sweep dropped. Only the report's own kinds of file: the user's
    # own pictures in a figures/ folder stay (--out may be any folder).
    figures_dir = out / "figures"
    for old in figures_dir.glob("*.png") if figures_dir.is_dir() else ():
        if old.name not in drawn and old.name.startswith(FIGURE_KINDS):
            old.unlink(missing_ok=True)
    files.write_text(out / "report.md", to_markdown(blocks, problems))
    files.write_text(out / "report.html", to_html(blocks))  # same blocks: same problems, counted once
    return Written([out / "report.md", out / "report.html"], problems)

