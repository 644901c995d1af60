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


def _without_blas_threads() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}


def _openblas_threads(code: str, env: dict[str, str]) -> list[int]:
    """In a fresh process running ``code``: the thread count of every loaded OpenBLAS."""
    probe = (
        f"{code}\nimport threadpoolctl\n"
        "print([i['num_threads'] for i in threadpoolctl.threadpool_info()"
        " if i['internal_api'] == 'openblas'])"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return eval(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(os.cpu_count() == 1, reason="OpenBLAS starts one thread on one CPU")
def test_numpys_openblas_runs_one_thread_whether_numpy_or_ddouble_is_imported_first():
    env = _without_blas_threads()
    assert _openblas_threads("import numpy", env) != [1]  # the library's own default
    assert _openblas_threads("import ddouble, numpy", env) == [1]
    assert _openblas_threads("import numpy, ddouble", env) == [1]


def test_a_blas_thread_count_the_user_set_is_kept():
    env = {**_without_blas_threads(), "OPENBLAS_NUM_THREADS": "2"}
    assert _openblas_threads("import numpy, ddouble", env) == [2]
    assert _openblas_threads("import ddouble, numpy", env) == [2]


_WALK_HASH = """
import hashlib
import ddouble
from ddouble.control.controller import Controller, ControllerConfig
from ddouble.robot.types import Command
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig

sim, ctl = PyBulletA1(SimConfig()), Controller(ControllerConfig())
state, h = sim.reset(), hashlib.sha256()
for k in range(600):
    t = k / 500
    cmd = ctl.step(state, Command() if t < 0.3 else Command(vx_m_s=1.0), t)
    h.update(cmd.tau_ff_nm.tobytes() + cmd.q_des_rad.tobytes() + cmd.dq_des_rad_s.tobytes())
    state = sim.step(cmd)
print(h.hexdigest())
"""


@pytest.mark.slow
def test_the_controllers_commands_are_bit_identical_on_one_or_two_blas_threads():
    def walk(threads: str) -> str:
        env = {**_without_blas_threads(), "OPENBLAS_NUM_THREADS": threads}
        out = subprocess.run(
            [sys.executable, "-c", _WALK_HASH], env=env, capture_output=True, text=True, timeout=300
        )
        assert out.returncode == 0, out.stderr
        return out.stdout.strip().splitlines()[-1]

    assert walk("1") == walk("2")
