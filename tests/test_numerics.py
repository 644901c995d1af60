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


def test_importing_ddouble_sets_every_pin_before_numpy_loads():
    shown = _python(
        "import ddouble, os, sys; from ddouble import numerics;"
        "print(numerics.fingerprint()); print([os.environ[k] for k in numerics.PINS])"
    ).splitlines()
    assert shown[0] == "pinned x86-64-v3"
    assert shown[1] == str(list(numerics.PINS.values()))


def test_a_variable_the_user_set_is_kept_and_named_in_the_fingerprint():
    shown = _python(
        "import ddouble, os; from ddouble import numerics;"
        "print(numerics.fingerprint()); print(os.environ['OPENBLAS_CORETYPE'])",
        OPENBLAS_CORETYPE="Sandybridge",
    ).splitlines()
    assert shown == ["partly pinned x86-64-v3 (OPENBLAS_CORETYPE=Sandybridge)", "Sandybridge"]


def test_numpy_loaded_before_ddouble_is_reported_as_partly_pinned():
    shown = _python("import numpy; from ddouble import numerics; print(numerics.fingerprint())")
    assert shown == "partly pinned x86-64-v3 (numpy loaded before ddouble)"


def test_ddouble_no_pin_leaves_the_kernels_to_the_libraries():
    shown = _python(
        "import ddouble, os; from ddouble import numerics;"
        "print(numerics.fingerprint()); print(sorted(set(os.environ) & set(numerics.PINS)))",
        DDOUBLE_NO_PIN="1",
    ).splitlines()
    assert shown == ["unpinned (DDOUBLE_NO_PIN is set)", "[]"]


def test_this_test_process_runs_with_the_pins():
    # pytest loads ddouble.numerics as a plugin (pyproject's addopts) before any conftest
    assert numerics.fingerprint() == "pinned x86-64-v3"
