"""Render the public Python API (``ddouble.__all__``) as Markdown: ``docs/api.md``.

``python tools/api_docs.py > docs/api.md`` regenerates it; a test checks that the
committed page matches the docstrings.
"""

from __future__ import annotations

import importlib
import inspect
import textwrap


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(…)"


def _section(name: str, obj) -> list[str]:
    kind = "class" if inspect.isclass(obj) else "function"
    out = [f"## `ddouble.{name}`", "", f"{kind} `{name}{_signature(obj)}`", ""]
    out += [inspect.getdoc(obj) or "(no docstring)", ""]
    if inspect.isclass(obj):
        for attr, member in sorted(vars(obj).items()):
            if attr.startswith("_") or not callable(member):
                continue
            out += [f"### `{name}.{attr}{_signature(member)}`", ""]
            out += [inspect.getdoc(member) or "(no docstring)", ""]
    return out


def render() -> str:
    """The Markdown page of the public API."""
    ddouble = importlib.import_module("ddouble")
    doc = inspect.getdoc(ddouble)
    usage = textwrap.dedent(doc.split("::", 1)[1].split("Names are imported", 1)[0]).strip()
    lines = [
        "# Python API",
        "",
        "What `import ddouble` offers (`ddouble.__all__`), rendered from the docstrings by",
        "`python tools/api_docs.py > docs/api.md`. Runnable examples are in `examples/`.",
        "",
        "```python",
        usage,
        "```",
        "",
    ]
    for name in sorted(n for n in ddouble.__all__ if n != "__version__"):
        lines += _section(name, getattr(ddouble, name))
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    print(render(), end="")
