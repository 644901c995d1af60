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


def summary_table(summary: dict[str, Any], keys: list[str] | None = None) -> str:
    """An HTML table of figures (name → value)."""
    rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{_fmt(summary[k])}</td></tr>"
        for k in (keys or list(summary))
        if k in summary
    )
    return f"<table class='kv'>{rows}</table>"


def grid_table(header: list[str], rows: list[list[Any]]) -> str:
    """An HTML table with a header row."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table class='grid'><tr>{head}</tr>{body}</table>"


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
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{intro}</p><p style='color:#777;font-size:.8em'>generated {stamp} by ddouble</p>"
        f"{body}</body></html>",
        encoding="utf-8",
    )
    return path
