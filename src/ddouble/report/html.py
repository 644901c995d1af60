"""One self-contained ``report.html`` per run or suite: figures inline, no external files."""

from __future__ import annotations

import base64
import datetime as dt
import html
import json
from pathlib import Path
from typing import Any


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | dict):
        return html.escape(json.dumps(v)[:300])
    return html.escape(str(v))


def summary_table(
    summary: dict[str, Any],
    keys: list[str] | None = None,
    notes: dict[str, str] | None = None,
) -> str:
    """An HTML table of figures (name → value), with a third column saying what each is
    when ``notes`` (name → one line) are given."""
    notes = notes or {}

    def row(k: str) -> str:
        note = f"<td class='meaning'>{html.escape(notes[k])}</td>" if notes else ""
        if notes and k not in notes:
            note = "<td></td>"
        return f"<tr><td>{html.escape(k)}</td><td>{_fmt(summary[k])}</td>{note}</tr>"

    rows = "".join(row(k) for k in (keys or list(summary)) if k in summary)
    return f"<table class='kv'>{rows}</table>"


def grid_table(header: list[str], rows: list[list[Any]]) -> str:
    """An HTML table with a header row."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table class='grid'><tr>{head}</tr>{body}</table>"


def check_card(checks: list[tuple[str, str, bool | None, str]]) -> str:
    """The pass/fail card a report opens with: one row per check.

    Args:
        checks: (what, measured value with its unit, passed: True / False / None for
            "not applicable", one-line meaning) per row.
    """
    rows = []
    for label, value, ok, meaning in checks:
        mark, cls = {True: ("✔ pass", "ok"), False: ("✘ fail", "bad"), None: ("–", "na")}[ok]
        rows.append(
            f"<tr class='{cls}'><td class='mark'>{mark}</td><td><b>{html.escape(label)}</b></td>"
            f"<td>{html.escape(value)}</td><td class='meaning'>{html.escape(meaning)}</td></tr>"
        )
    return f"<table class='card'>{''.join(rows)}</table>"


def glossary(terms: dict[str, str]) -> str:
    """A definition list of the report's terms."""
    items = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>" for k, v in terms.items())
    return f"<dl class='glossary'>{items}</dl>"


def image_tag(path: Path, caption: str = "") -> str:
    """A PNG embedded as a data URI, with a caption."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    cap = html.escape(caption or Path(path).stem.replace("_", " "))
    img = f"<img src='data:image/png;base64,{data}' alt='{cap}'>"
    return f"<figure>{img}<figcaption>{cap}</figcaption></figure>"


_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}
h1{font-size:1.5em} h2{font-size:1.2em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;margin:.5em 0} td,th{border:1px solid #ddd;padding:.25em .6em;
font-size:.9em;text-align:left} th{background:#f4f4f4} figure{margin:1em 0}
img{max-width:100%} figcaption{font-size:.85em;color:#555} .ok{color:#080} .bad{color:#b00}
table.card{width:100%} table.card td{font-size:1em;padding:.4em .7em}
table.card tr.ok{background:#eef8ee} table.card tr.bad{background:#fbecec}
table.card tr.na{background:#f6f6f6;color:#666} td.mark{white-space:nowrap;font-weight:bold}
td.meaning{color:#555;font-size:.85em} .banner{background:#fff4d6;border:1px solid #e0c060;
padding:.5em .8em} dl.glossary dt{font-weight:bold;margin-top:.4em}
dl.glossary dd{margin-left:1.2em}
pre{overflow-x:auto} code{overflow-wrap:anywhere}
@media (max-width:800px){body{margin:1em .6em} table{display:block;overflow-x:auto}}
"""


def write_report(
    path: str | Path,
    title: str,
    sections: list[tuple[str, str]],
    intro: str = "",
) -> Path:
    """Write a self-contained HTML page.

    Args:
        path: output file.
        title: page title.
        sections: (heading, HTML body) pairs, in order.
        intro: HTML placed under the title.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = "".join(f"<h2>{html.escape(h)}</h2>{b}" for h, b in sections)
    path.write_text(
        f"<!doctype html><html><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{intro}</p><p style='color:#777;font-size:.8em'>generated {stamp} by ddouble</p>"
        f"{body}</body></html>",
        encoding="utf-8",
    )
    return path
