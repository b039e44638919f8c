"""The experiments' reports: report.md and report.html per experiment, index.md and index.html for `all`."""

import html
import json
import os

from hosc.experiments.common import CALIBRATION, OUTCOME, PAPER_FIGURES
from hosc.experiments.sweep import WriteAtomic


def FormatMeasured(value) -> str:
    """A claim's measured figure as compact JSON, floats to 4 significant digits (0.04, not 0.039999999999999994)."""

    def rounded(v):
        if isinstance(v, float):
            return float(f"{v:.4g}")
        if isinstance(v, dict):
            return {k: rounded(x) for k, x in v.items()}
        if isinstance(v, list):
            return [rounded(x) for x in v]
        return v

    from hosc.experiments.sweep import Strict

    return json.dumps(rounded(Strict(value)))


def ClaimResult(claim: dict) -> str:
    """A claim's result: holds, or does not hold with the reasons its figures could not be used (if any)."""
    if claim["holds"]:
        return "holds"
    reasons = claim.get("reasons") or []
    return "does not hold" + (f" ({'; '.join(reasons)})" if reasons else "")


def _count(claims: list) -> str:
    return f"{sum(c['holds'] for c in claims)} of {len(claims)}"


def ClaimTotals(claims: list) -> str:
    """The totals of claims that each name their `experiment`: the outcomes of the paper's figures, then apart the
    calibrations (figures the parameters were tuned to reach) and each experiment beyond the paper."""
    paper = [c for c in claims if c["experiment"] in PAPER_FIGURES]
    outcomes = [c for c in paper if c["label"] == OUTCOME]
    apart = []
    calibrations = [c for c in paper if c["label"] == CALIBRATION]
    if calibrations:
        apart.append(f"{_count(calibrations)} calibrations reached (figures the parameters were tuned to reach)")
    for name in dict.fromkeys(c["experiment"] for c in claims if c["experiment"] not in PAPER_FIGURES):
        apart.append(f"{name}: {_count([c for c in claims if c['experiment'] == name])} hold")
    sentences = [f"{_count(outcomes)} outcomes of the paper's figures hold."] if outcomes else []
    if apart:
        sentences.append("Counted apart: " + "; ".join(apart) + ".")
    return " ".join(sentences) if sentences else "No claims."


def _markdown_table(columns, rows) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return lines + ["| " + " | ".join(str(cell).replace("|", "/") for cell in row) + " |" for row in rows]


def _html_table(columns, rows) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in row) + "</tr>" for row in rows)
    return f"<table border='1' cellpadding='4'><tr>{head}</tr>{body}</table>"


def TableMarkdown(table: dict) -> list[str]:
    """An experiment's table of figures (`results["tables"]`: title, columns, rows of cells) as Markdown lines."""
    return [f"**{table['title']}**", "", *_markdown_table(table["columns"], table["rows"])]


def WriteReport(name: str, out: str, results: dict, *, index: bool = False) -> None:
    """report.md and report.html (index.md and index.html for `all`): the claims table, notes, the experiment's
    tables of figures and the plots."""
    claims = results["claims"] if index else [{**c, "experiment": name} for c in results["claims"]]
    columns = (["experiment"] if index else []) + ["claim", "label", "statement", "measured (hosc)", "target", "result"]

    def cells(c):
        row = [c["experiment"]] if index else []
        return row + [c["id"], c["label"], c["statement"], FormatMeasured(c["measured"]), c["target"], ClaimResult(c)]

    if index:
        images = [
            f"{experiment}/{f}"
            for experiment in dict.fromkeys(c["experiment"] for c in claims)
            for f in sorted(os.listdir(os.path.join(out, experiment)))
            if f.endswith(".png")
        ]
    else:
        images = sorted(f for f in os.listdir(out) if f.endswith(".png"))
    title = "hosc against the paper (Hutter et al., RSS 2012)" if index else f"hosc-experiment {name}"
    summary = ClaimTotals(claims)
    markdown = [f"# {title}", "", summary, "", *_markdown_table(columns, [cells(c) for c in claims])]
    markdown += [""] + [f"- {note}" for note in results.get("notes", [])]
    for table in results.get("tables", []):
        markdown += ["", *TableMarkdown(table)]
    if index:
        markdown += [""] + [f"- [{e}]({e}/report.md)" for e in dict.fromkeys(c["experiment"] for c in claims)]
    markdown += [""] + [f"![{image}]({image})" for image in images] + [""]
    WriteAtomic(os.path.join(out, "index.md" if index else "report.md"), "\n".join(markdown))
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{summary}</p>{_html_table(columns, [cells(c) for c in claims])}"
        + "".join(f"<p>{html.escape(note)}</p>" for note in results.get("notes", []))
        + "".join(
            f"<p><b>{html.escape(table['title'])}</b></p>{_html_table(table['columns'], table['rows'])}"
            for table in results.get("tables", [])
        )
        + "".join(f"<p><img src='{html.escape(image)}'></p>" for image in images)
        + "</body></html>"
    )
    WriteAtomic(os.path.join(out, "index.html" if index else "report.html"), page)


# The README's table of the paper's figures sits between these lines; WriteResultsDoc rewrites what is between.
README_TABLE_BEGIN = "<!-- results table: written by hosc-experiment all --docs docs -->"
README_TABLE_END = "<!-- end of results table -->"
_TITLES = {
    "speed": "Speed",
    "fig4": "Fig. 4",
    "fig5": "Fig. 5",
    "fig6": "Fig. 6",
    "fig7": "Fig. 7",
    "fig9": "Fig. 9",
    "robustness": "Robustness",
    "terrain": "Terrain",
    "solvers": "Solvers",
    "trot": "Trot",
    "scaling": "Scaling",
}


def _topic(name: str) -> str:
    """What the experiment measures: its module docstring's first paragraph, after the figure's name."""
    import importlib

    doc = importlib.import_module(f"hosc.experiments.{name}").__doc__ or ""
    text = " ".join(doc.strip().split("\n\n")[0].split())
    text = text.split(": ", 1)[1] if ": " in text else text
    return text if text.startswith("hosc") else text[:1].upper() + text[1:]


# Left out of results.md's figure tables: each trial's raw metrics and the speed stages' table above them
# (results.json keeps both).
_NOT_IN_TABLES = ("trials", "stages")


def _flat(metrics, prefix: str = "", depth: int = 0) -> list[tuple[str, object]]:
    rows = []
    for key, value in (metrics or {}).items():
        if depth == 0 and key in _NOT_IN_TABLES:
            continue
        name = f"{prefix}{key}"
        if isinstance(value, dict) and depth < 2:
            rows += _flat(value, f"{name}.", depth + 1)
        elif not isinstance(value, (dict, list)) or len(json.dumps(value)) <= 80:
            rows.append((name, value))
    return rows


def _speed_section(results: dict) -> list[str]:
    metrics = results.get("metrics", {})
    stages = metrics.get("stages", {})
    if not stages:
        return []
    baseline = stages.get("tick_joint_pd_baseline", {}).get("median_us")
    lines = ["| stage | median [us] | p99 [us] | max [us] | x joint PD baseline |", "|---|---|---|---|---|"]
    for name, row in stages.items():
        ratio = f"{row['median_us'] / baseline:.2f}" if baseline else ""
        lines.append(f"| `{name}` | {row['median_us']:.0f} | {row['p99_us']:.0f} | {row['max_us']:.0f} | {ratio} |")
    walk = metrics.get("flatwalk", {})
    if metrics.get("flatwalk_realtime_factor") is not None:
        lines += [
            "",
            f"FlatWalk to its end: {walk['sim_time_s']:.1f} s simulated in {walk['wall_time_s']:.1f} s, realtime "
            f"factor {metrics['flatwalk_realtime_factor']:.2f}; the controller's update inside the walk "
            f"{walk['controller_tick_median_us']:.0f} us median, {walk['controller_tick_p99_us']:.0f} us p99.",
        ]
    return lines + [""]


def _results(out: str, name: str) -> dict | None:
    path = os.path.join(out, name, "results.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def WriteResultsDoc(out: str, docs: str, readme: str | None = None) -> None:
    """docs/results.md from the results.json files that `hosc-experiment all --out OUT` wrote, and those of the
    experiments not part of all that were run into OUT/<name> (`hosc-experiment solvers --out OUT/solvers`),
    the experiments' plots copied beside it, and (given the README's path) the README's table of the paper's
    figures between README_TABLE_BEGIN and README_TABLE_END. Nothing in them is written by hand; the page names
    the commit its results were run at, and a test checks that it names only claims, targets and scenarios that
    the code has."""
    import shutil

    from hosc.experiments.common import ALL_EXPERIMENTS, EXPERIMENTS

    with open(os.path.join(out, "results.json")) as f:
        index = json.load(f)
    os.makedirs(docs, exist_ok=True)
    run = index.get("run", {})
    apart = [
        name
        for name in EXPERIMENTS
        if name not in (*ALL_EXPERIMENTS, "all") and name not in index.get("metrics", {}) and _results(out, name)
    ]
    claims = index["claims"] + [
        {**claim, "experiment": name} for name in apart for claim in _results(out, name).get("claims", [])
    ]
    lines = [
        "# Results",
        "",
        f"Written by `hosc-experiment all --docs` from the results of one run at commit {run.get('commit', '?')}, "
        f"on {run.get('date', '?')}: "
        f"{run.get('cpus', '?')} CPUs ({run.get('processor', '?')}), Python {run.get('python', '?')}, "
        f"Drake {run.get('drake', '?')}, {run.get('workers', '?')} worker(s), {run.get('seeds', '?')} seeds per "
        f"robustness scenario"
        + (f"; {', '.join(apart)} (not part of all) from their own runs into the same folder" if apart else "")
        + f". {ClaimTotals(claims)}",
        "",
    ]
    summary_at = len(lines)
    table = ["| | what hosc measures | outcomes that hold | calibrations reached |", "|---|---|---|---|"]
    for name in [*index.get("metrics", {}), *apart]:
        results = _results(out, name)
        if results is None:
            continue
        mine = results.get("claims", [])
        lines += [f'<a id="{name}"></a>', "", f"## {_TITLES.get(name, name)} (`hosc-experiment {name}`)", ""]
        lines += [_topic(name), ""]
        own = results.get("run")
        if name in apart and own and own.get("commit") != run.get("commit"):
            # An experiment not part of all, run at another commit than all's: the section says which.
            lines += [
                f"Run on its own at commit {own.get('commit', '?')}, on {own.get('date', '?')}, with "
                f"{own.get('workers', '?')} worker(s) and {own.get('seeds', '?')} seeds.",
                "",
            ]
        if name == "speed":
            lines += _speed_section(results)
        if mine:
            lines += ["| claim | label | statement | measured | target | result |", "|---|---|---|---|---|---|"]
            for c in mine:
                cells = (c["id"], c["label"], c["statement"], FormatMeasured(c["measured"]), c["target"])
                lines.append("| " + " | ".join(cell.replace("|", "/") for cell in (*cells, ClaimResult(c))) + " |")
            lines.append("")
        lines += [f"- {note}" for note in results.get("notes", [])]
        for figures in results.get("tables", []):
            lines += ["", *TableMarkdown(figures)]
        rows = _flat(results.get("metrics"))
        if rows:
            lines += ["", "<details><summary>All figures of this experiment</summary>", ""]
            lines += ["| figure | value |", "|---|---|"] + [f"| `{k}` | {FormatMeasured(v)} |" for k, v in rows]
            lines += ["", "</details>"]
        lines.append("")
        for image in sorted(f for f in os.listdir(os.path.join(out, name)) if f.endswith(".png")):
            shutil.copyfile(os.path.join(out, name, image), os.path.join(docs, image))
            lines += [f"![{image}]({image})", ""]
        wall = results.get("wall_time_s")
        resumed = (own or {}).get("resumed", 0)
        if wall is not None and resumed:
            # A resumed run (hosc-experiment resumes from the trials already in its folder) times only its own part.
            lines += [
                f"Wall time: {wall:.0f} s, of a run that took {resumed} of its {own.get('trials', '?')} trials "
                "finished from an earlier run into the same folder.",
                "",
            ]
        else:
            lines += [f"Wall time: {wall:.0f} s." if wall is not None else "", ""]
        if name != "speed":
            outcomes, calibrations = ([c for c in mine if c["label"] == label] for label in (OUTCOME, CALIBRATION))
            counts = [_count(group) if group else "none" for group in (outcomes, calibrations)]
            table.append(
                f"| [{_TITLES.get(name, name)}](docs/results.md#{name}) | {_topic(name)} | {counts[0]} | {counts[1]} |"
            )
    local = [row.replace("(docs/results.md#", "(#") for row in table]
    lines[summary_at:summary_at] = [*local, ""]
    WriteAtomic(os.path.join(docs, "results.md"), "\n".join(lines).rstrip() + "\n")
    if readme is not None:
        with open(readme) as f:
            text = f.read()
        if README_TABLE_BEGIN not in text or README_TABLE_END not in text:
            raise ValueError(
                f"{readme} has no results table: it needs the lines {README_TABLE_BEGIN} and {README_TABLE_END}"
            )
        begin, end = text.index(README_TABLE_BEGIN) + len(README_TABLE_BEGIN), text.index(README_TABLE_END)
        WriteAtomic(readme, text[:begin] + "\n" + "\n".join(table) + "\n" + text[end:])
