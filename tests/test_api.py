"""The public Python API: light to import, documented in docs/api.md, its examples run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import ddouble

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "examples").glob("*.py"))


def test_import_ddouble_loads_no_simulator_and_no_torch() -> None:
    code = "import sys, ddouble; print(sorted({'pybullet', 'torch', 'mujoco'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_every_public_name_resolves_and_has_a_docstring() -> None:
    for name in ddouble.__all__:
        obj = getattr(ddouble, name)
        if name != "__version__":
            assert (obj.__doc__ or "").strip(), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        ddouble.nope  # noqa: B018


def test_docs_api_md_is_rendered_from_the_current_docstrings() -> None:
    out = subprocess.run(
        [sys.executable, str(REPO / "tools" / "api_docs.py")],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    )
    assert out.stdout == (REPO / "docs" / "api.md").read_text(), (
        "docs/api.md is stale: python tools/api_docs.py > docs/api.md"
    )


def test_to_pandas_says_how_to_get_pandas_when_it_is_missing(monkeypatch) -> None:
    log = ddouble.TableLog()
    log.append({"time_s": 0.0})
    assert log.to_arrow().num_rows == 1
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "pandas", None)  # as if not installed
        with pytest.raises(ImportError, match=r"pip install pandas.*to_arrow"):
            log.to_pandas()


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_every_example_runs(script: Path, tmp_path: Path) -> None:
    assert len(EXAMPLES) >= 4
    if script.stem == "replay_a_log":  # reads what run_the_double writes
        subprocess.run(
            [sys.executable, str(REPO / "examples" / "run_the_double.py")],
            cwd=tmp_path,
            check=True,
            capture_output=True,
        )
    out = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip()
