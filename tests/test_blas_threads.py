"""numpy's OpenBLAS runs one thread in a ddouble process, on every CPU (ddouble.numerics)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

from ddouble import numerics

#: With one usable CPU, OpenBLAS starts one thread whatever it is told.
several_cpus = pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2, reason="OpenBLAS starts one thread on one usable CPU"
)


def _env(**env: str) -> dict[str, str]:
    """This process's environment without any thread count OpenBLAS reads, plus ``env``."""
    clean = {
        k: v
        for k, v in os.environ.items()
        if k not in numerics.BLAS_THREAD_VARS and k != numerics.OPT_OUT
    }
    return {**clean, **env}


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
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


@several_cpus
def test_numpys_openblas_runs_one_thread_whether_numpy_or_ddouble_is_imported_first():
    assert _openblas_threads("import numpy", _env()) != [1]  # the library's own default
    assert _openblas_threads("import ddouble, numpy", _env()) == [1]
    assert _openblas_threads("import numpy, ddouble", _env()) == [1]


@several_cpus
def test_scipys_own_openblas_is_held_to_one_thread_too():
    counts = _openblas_threads("import numpy, scipy.linalg, ddouble", _env())
    assert counts and set(counts) == {1}


@several_cpus
def test_a_blas_thread_count_the_user_set_is_kept_and_named_in_the_fingerprint():
    for name in numerics.BLAS_THREAD_VARS:
        env = _env(**{name: "2"})
        assert _openblas_threads("import numpy, ddouble", env) == [2], name
        assert _openblas_threads("import ddouble, numpy", env) == [2], name
    shown = subprocess.run(
        [sys.executable, "-c", "import ddouble; print(ddouble.numerics.fingerprint())"],
        env=_env(OMP_NUM_THREADS="2"),
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout.strip()
    assert "BLAS threads OMP_NUM_THREADS=2" in shown


@several_cpus
def test_an_empty_thread_variable_counts_as_unset():
    assert _openblas_threads("import numpy, ddouble", _env(OPENBLAS_NUM_THREADS="")) == [1]


@several_cpus
def test_ddouble_no_pin_leaves_the_blas_threads_to_the_library():
    env = _env(DDOUBLE_NO_PIN="1")
    assert _openblas_threads("import numpy, ddouble", env) != [1]


@several_cpus
def test_a_limit_set_later_from_another_thread_still_takes_effect():
    code = (
        "import numpy, ddouble, threading, threadpoolctl\n"
        "t = threading.Thread(target=threadpoolctl.threadpool_limits, args=(2, 'blas'))\n"
        "t.start(); t.join()"
    )
    assert _openblas_threads(code, _env()) == [2]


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
@several_cpus
def test_the_controllers_commands_are_bit_identical_on_one_or_two_blas_threads():
    def walk(threads: str) -> str:
        out = subprocess.run(
            [sys.executable, "-c", _WALK_HASH],
            env=_env(OPENBLAS_NUM_THREADS=threads),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr
        return out.stdout.strip().splitlines()[-1]

    assert walk("1") == walk("2")
