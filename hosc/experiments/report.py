"""The experiments' reports: report.md and report.html per experiment, index.md and index.html for `all`."""

import html
import json
import os
import re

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


# The head of a section's claims table (WriteResultsSection reads the claims back from it).
_CLAIMS_HEAD = "| claim | label | statement | measured | target | result |"


def _header(described: str, apart: list, claims: list) -> str:
    """results.md's header line: how the results of `all` were run (`described`), the experiments not part of all
    on the page, and the claims' totals."""
    return (
        described
        + (
            f"; {', '.join(apart)} (not part of all) from their own runs, each section naming its commit where it is "
            "not all's"
            if apart
            else ""
        )
        + f". {ClaimTotals(claims)}"
    )


def _section(name: str, folder: str, results: dict, docs: str, all_commit: str | None) -> tuple[list[str], str]:
    """One experiment's section of results.md (from its results.json, `results`, and the plots in `folder`, which
    are copied into `docs`) and its row of the summary table. A section of an experiment not part of all that ran
    at another commit than all's (`all_commit`) names its own."""
    import shutil

    from hosc.experiments.common import ALL_EXPERIMENTS

    mine = results.get("claims", [])
    lines = [f'<a id="{name}"></a>', "", f"## {_TITLES.get(name, name)} (`hosc-experiment {name}`)", ""]
    lines += [_topic(name), ""]
    own = results.get("run")
    if name not in ALL_EXPERIMENTS and own and own.get("commit") != all_commit:
        campaigns = own.get("campaigns")
        only = f" (the robustness campaign's draws of {', '.join(campaigns)} only)" if campaigns else ""
        lines += [
            f"Run on its own at commit {own.get('commit', '?')}, on {own.get('date', '?')}, with "
            f"{own.get('workers', '?')} worker(s) and {own.get('seeds', '?')} seeds{only}.",
            "",
        ]
    if name == "speed":
        lines += _speed_section(results)
    if mine:
        lines += [_CLAIMS_HEAD, "|---|---|---|---|---|---|"]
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
    for image in sorted(f for f in os.listdir(folder) if f.endswith(".png")):
        shutil.copyfile(os.path.join(folder, image), os.path.join(docs, image))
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
    elif wall is not None:
        lines += [f"Wall time: {wall:.0f} s.", ""]
    while lines[-1] == "":  # one blank line closes a section, whatever it holds
        lines.pop()
    lines.append("")
    outcomes, calibrations = ([c for c in mine if c["label"] == label] for label in (OUTCOME, CALIBRATION))
    counts = [_count(group) if group else "none" for group in (outcomes, calibrations)]
    row = f"| [{_TITLES.get(name, name)}](docs/results.md#{name}) | {_topic(name)} | {counts[0]} | {counts[1]} |"
    return lines, row


_SUMMARY_HEAD = ["| | what hosc measures | outcomes that hold | calibrations reached |", "|---|---|---|---|"]


def _write_page(docs: str, header: str, sections: dict, rows: dict, readme: str | None) -> None:
    """results.md from its header line and its sections (name -> lines) in order, with the summary table of their
    `rows` (the speed section has none) below the header, and the README's copy of that table."""
    table = _SUMMARY_HEAD + [rows[name] for name in sections if name in rows]
    local = [row.replace("(docs/results.md#", "(#") for row in table]
    lines = ["# Results", "", header, "", *local, ""]
    for section in sections.values():
        lines += section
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


def WriteResultsDoc(out: str, docs: str, readme: str | None = None) -> None:
    """docs/results.md from the results.json files that `hosc-experiment all --out OUT` wrote, and those of the
    experiments not part of all that were run into OUT/<name> (`hosc-experiment solvers --out OUT/solvers`),
    the experiments' plots copied beside it, and (given the README's path) the README's table of the paper's
    figures between README_TABLE_BEGIN and README_TABLE_END. Nothing in them is written by hand; the page names
    the commit its results were run at, and a test checks that it names only claims, targets and scenarios that
    the code has. WriteResultsSection replaces one section of an experiment not part of all."""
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
    described = (
        f"Written by `hosc-experiment all --docs` from the results of one run at commit {run.get('commit', '?')}, "
        f"on {run.get('date', '?')}: "
        f"{run.get('cpus', '?')} CPUs ({run.get('processor', '?')}), Python {run.get('python', '?')}, "
        f"Drake {run.get('drake', '?')}, {run.get('workers', '?')} worker(s), {run.get('seeds', '?')} seeds per "
        f"robustness scenario"
    )
    sections, rows = {}, {}
    for name in [*index.get("metrics", {}), *apart]:
        results = _results(out, name)
        if results is None:
            continue
        sections[name], row = _section(name, os.path.join(out, name), results, docs, run.get("commit"))
        if name != "speed":
            rows[name] = row
    _write_page(docs, _header(described, apart, claims), sections, rows, readme)


# What WriteResultsSection reads back from results.md: the header's account of all's run, the sections by their
# anchors, a claim's row (id, label, statement, measured, target, result) and a summary table row's section.
_DESCRIBED = re.compile(r"^(Written by .*? seeds per robustness scenario)", re.MULTILINE)
_ALL_COMMIT = re.compile(r"from the results of one run at commit ([0-9a-f]{7,40})")
_ANCHOR = re.compile(r'^<a id="(\w+)"></a>$', re.MULTILINE)
_ROW_SECTION = re.compile(r"^\| \[[^]]*\]\(#(\w+)\)")


def _page_claims(name: str, lines: list[str]) -> list[dict]:
    """The claims of a section as results.md shows them (the rows of its claims table): id, label and whether it
    holds."""
    claims = []
    if _CLAIMS_HEAD not in lines:
        return claims
    for line in lines[lines.index(_CLAIMS_HEAD) + 2 :]:
        if not line.startswith("| "):
            break
        cells = line.removeprefix("| ").removesuffix(" |").split(" | ")
        claims.append({"id": cells[0], "label": cells[1], "experiment": name, "holds": cells[-1] == "holds"})
    return claims


def WriteResultsSection(name: str, out: str, docs: str, readme: str | None = None) -> None:
    """Replaces (or adds) the section of `name`, an experiment not part of all, in DOCS/results.md with the results
    that `hosc-experiment NAME --out OUT` wrote, and with it the header's totals and the summary table (and the
    README's copy, given its path); the rest of the page, written by WriteResultsDoc, stays as it is. The section
    names the commit it ran at."""
    from hosc.experiments.common import ALL_EXPERIMENTS, EXPERIMENTS

    if name in (*ALL_EXPERIMENTS, "all"):
        raise ValueError(f"{name} is part of all: its section is written by hosc-experiment all --docs")
    path = os.path.join(docs, "results.md")
    if not os.path.exists(path):
        raise ValueError(f"{path} does not exist: write it first with hosc-experiment all --docs {docs}")
    with open(path) as f:
        page = f.read()
    described, all_commit = _DESCRIBED.search(page), _ALL_COMMIT.search(page)
    anchors = list(_ANCHOR.finditer(page))
    if described is None or all_commit is None or not anchors:
        raise ValueError(f"{path} is not a page that hosc-experiment all --docs wrote")
    sections = {}
    for anchor, following in zip(anchors, [*anchors[1:], None], strict=True):
        end = following.start() if following is not None else len(page)
        # The section's lines as _write_page joined them (the newline before the next anchor is the join's).
        sections[anchor.group(1)] = page[anchor.start() : end].removesuffix("\n").split("\n")
    if sections[anchors[-1].group(1)][-1] != "":  # the page's end lost the last section's closing blank line
        sections[anchors[-1].group(1)].append("")
    rows = {}
    for line in page.split("\n\n")[2].splitlines():
        match = _ROW_SECTION.match(line)
        if match:
            rows[match.group(1)] = line.replace("](#", "](docs/results.md#", 1)
    with open(os.path.join(out, "results.json")) as f:
        results = json.load(f)
    sections[name], rows[name] = _section(name, out, results, docs, all_commit.group(1))
    order = [n for n in sections if n in ALL_EXPERIMENTS] + [
        n for n in EXPERIMENTS if n in sections and n not in ALL_EXPERIMENTS
    ]
    sections = {n: sections[n] for n in order}
    claims = [c for n, lines in sections.items() for c in _page_claims(n, lines)]
    apart = [n for n in sections if n not in ALL_EXPERIMENTS]
    _write_page(docs, _header(described.group(1), apart, claims), sections, rows, readme)
