"""The experiments' reports: report.md and report.html per experiment, index.md and index.html for `all`."""

import html
import json
import os

from hosc.experiments.sweep import WriteAtomic


def _measured(value) -> str:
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


def WriteReport(name: str, out: str, results: dict, *, index: bool = False) -> None:
    """report.md and report.html (index.md and index.html for `all`): the claims table, notes and the plots."""
    claims = results["claims"]
    held = sum(c["holds"] for c in claims)
    columns = (["experiment"] if index else []) + ["claim", "statement", "measured (hosc)", "target", "result"]

    def cells(c):
        row = [c["experiment"]] if index else []
        return row + [
            c["id"],
            c["statement"],
            _measured(c["measured"]),
            c["target"],
            "holds" if c["holds"] else "does not hold",
        ]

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
    summary = f"{held} of {len(claims)} claims hold."
    markdown = [f"# {title}", "", summary, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    markdown += ["| " + " | ".join(str(x).replace("|", "/") for x in cells(c)) + " |" for c in claims]
    markdown += [""] + [f"- {note}" for note in results.get("notes", [])]
    if index:
        markdown += [""] + [f"- [{e}]({e}/report.md)" for e in dict.fromkeys(c["experiment"] for c in claims)]
    markdown += [""] + [f"![{image}]({image})" for image in images] + [""]
    WriteAtomic(os.path.join(out, "index.md" if index else "report.md"), "\n".join(markdown))
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in cells(c)) + "</tr>" for c in claims)
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{summary}</p><table border='1' cellpadding='4'><tr>{head}</tr>{rows}</table>"
        + "".join(f"<p>{html.escape(note)}</p>" for note in results.get("notes", []))
        + "".join(f"<p><img src='{html.escape(image)}'></p>" for image in images)
        + "</body></html>"
    )
    WriteAtomic(os.path.join(out, "index.html" if index else "report.html"), page)
