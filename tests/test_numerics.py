"""The numerical kernels are pinned when ddouble is imported (ddouble.numerics)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ddouble import numerics

pytestmark = pytest.mark.skipif(
    numerics.cpu_level() not in ("x86-64-v3", "x86-64-v4"),
    reason="the pins apply on x86-64 CPUs with AVX2 and FMA only",
)


def _python(code: str, **env: str) -> str:
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINS}
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def _fingerprint_and(expression: str, **env: str) -> list[str]:
    """In a fresh process that imports ddouble first: its fingerprint, then ``expression``."""
    return _python(
        "import ddouble, os; from ddouble import numerics;"
        f"print(numerics.fingerprint()); print({expression})",
        **env,
    ).splitlines()


def test_importing_ddouble_sets_every_pin_before_numpy_loads():
    shown = _fingerprint_and("[os.environ[k] for k in numerics.PINS]")
    assert shown[0] == "pinned x86-64-v3"
    assert shown[1] == str(list(numerics.PINS.values()))


def test_a_variable_the_user_set_is_kept_and_named_in_the_fingerprint():
    shown = _fingerprint_and("os.environ['OPENBLAS_CORETYPE']", OPENBLAS_CORETYPE="Sandybridge")
    assert shown == ["partly pinned x86-64-v3 (OPENBLAS_CORETYPE=Sandybridge)", "Sandybridge"]


def test_numpy_loaded_before_ddouble_is_reported_as_partly_pinned():
    shown = _python("import numpy; from ddouble import numerics; print(numerics.fingerprint())")
    assert shown == "partly pinned x86-64-v3 (numpy loaded before ddouble)"


def test_ddouble_no_pin_leaves_the_kernels_to_the_libraries():
    shown = _fingerprint_and("sorted(set(os.environ) & set(numerics.PINS))", DDOUBLE_NO_PIN="1")
    assert shown == ["unpinned (DDOUBLE_NO_PIN is set)", "[]"]


def test_this_test_process_runs_with_the_pins():
    # pytest loads ddouble.numerics as a plugin (pyproject's addopts) before any conftest
    assert numerics.fingerprint() == "pinned x86-64-v3"
