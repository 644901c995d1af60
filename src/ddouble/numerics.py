"""Pinned numerical kernels: the libraries' code paths chosen by ddouble, not by the CPU.

OpenBLAS, numpy, PyTorch and oneDNN each pick their kernels by the CPU they find
(OpenBLAS: its Haswell kernels on an AMD EPYC, its SkylakeX kernels on an AVX-512 Xeon).
Kernels of different widths add in different orders, so their results differ in the last
bits, and the controller runs closed loop, so those bits grow into a different trajectory.
Measured:

* on one AMD EPYC, forcing OpenBLAS from its Haswell to its Sandybridge kernels changed 50
  of a walk log's 80 columns;
* the benchmark suite re-collected on that EPYC no longer had the checksums of the same
  trials collected on another machine in an earlier session, with the same locked library
  versions (the shipped model's PyBullet scores agreed to about 1e-7; in MuJoCo the turning
  tiles' FR MAE moved from 21.6 to 21.0 %), and the README's picture differed by 1–2 grey
  levels in five values.  That machine's CPU was not recorded, so that its kernels were
  the cause is likely, not shown.

:func:`pin` therefore chooses the kernels at the x86-64-v3 level (AVX2 and FMA, no
AVX-512), by setting, unless already set,

* ``OPENBLAS_CORETYPE=Haswell`` (numpy's and scipy's OpenBLAS),
* ``NPY_DISABLE_CPU_FEATURES=X86_V4 AVX512_ICL AVX512_SPR`` (numpy ≥ 2.4's own SIMD loops),
* ``ATEN_CPU_CAPABILITY=avx2`` and ``ONEDNN_MAX_CPU_ISA=AVX2`` (PyTorch's kernels and its
  oneDNN convolutions),
* ``MKL_CBWR=AVX2`` (PyTorch's MKL; on CPUs other than Intel's, MKL ignores it).

The libraries read them when they load, so :func:`pin` runs when ``ddouble`` is first
imported and cannot act on a numpy or torch imported before (:func:`fingerprint` says so).
It does nothing where it does not apply (a CPU without AVX2 and FMA, a platform whose CPU
flags it cannot read, not x86-64) or when ``DDOUBLE_NO_PIN=1``.  A variable the user set
is left as it is.  Still free to differ: oneDNN's and MKL's blocking, which may follow the
cache sizes.

It also holds OpenBLAS to one thread (:data:`THREADS`), on every CPU: it sets
``OPENBLAS_NUM_THREADS=1`` unless the user set a thread count OpenBLAS reads
(``OPENBLAS_NUM_THREADS``, ``GOTO_NUM_THREADS`` or ``OMP_NUM_THREADS``), and where numpy
is loaded already it resizes the loaded OpenBLAS thread pools with threadpoolctl.  The
controller's products are small (the largest, the MPC's BᵀB, has B at most 130 × 120), and
when the other cores are busy BLAS threads wait for each other: with one busy process per
core, ``ddouble bench controller`` gave a step p99 of 11.5–12.9 ms on OpenBLAS's default
two threads against 5.0–5.2 ms on one (``benchmarks/README.md``).  The controller's
commands are bit-identical on one or two threads (a slow test), but other products can
differ in the last bits with the thread count, so a count other than 1 is named in
:func:`fingerprint`.  torch's own thread pool is not touched (training and evaluation set
it themselves).
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass, field
from functools import cache

#: The variables :func:`pin` sets, and their values.
PINS = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "AVX2",
}
#: The thread count set the same way, on every CPU.
THREADS = {"OPENBLAS_NUM_THREADS": "1"}
#: The variables OpenBLAS takes its thread count from, in its order: one the user set (not
#: empty) is left as it is.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")
#: Set to 1 to leave the kernels and threads to the libraries.
OPT_OUT = "DDOUBLE_NO_PIN"
#: The modules whose import reads the pins.
_READ_BY = ("numpy", "torch")


@dataclass(frozen=True)
class Pinning:
    """What :func:`pin` did: ``values`` (the variables as they stand, the user's included),
    ``late`` (modules already imported, on which the pins had no effect), ``reason``
    (why nothing was pinned, or "") and ``threads`` (what holds OpenBLAS's thread count:
    ``"ddouble"``, the user's variable as ``NAME=VALUE``, or why it could not be held)."""

    values: dict[str, str] = field(default_factory=dict)
    late: tuple[str, ...] = ()
    reason: str = ""
    threads: str = ""


@cache
def _cpuinfo(key: str) -> str:
    """The first ``key`` line's value in Linux ``/proc/cpuinfo`` ("" elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith(key):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (empty where they cannot be read)."""
    return frozenset(_cpuinfo("flags").split())


def cpu_model() -> str:
    """The CPU's model name, or the platform's processor string."""
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def cpu_level() -> str:
    """The CPU's level as the pins see it: ``x86-64-v4`` (AVX-512), ``x86-64-v3`` (AVX2 and
    FMA), ``x86-64 (flags unknown)`` where they cannot be read, or ``other``."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "other"
    flags = _cpu_flags()
    if not flags:
        return "x86-64 (flags unknown)"
    if not {"avx2", "fma"} <= flags:
        return "other"
    return "x86-64-v4" if "avx512f" in flags else "x86-64-v3"


def blas_threads_setting() -> tuple[str, str] | None:
    """The user's OpenBLAS thread-count variable, ``(name, value)``, or None."""
    for name in BLAS_THREAD_VARS:
        value = os.environ.get(name, "")
        if value:
            return name, value
    return None


def _limit_threads() -> str:
    """Hold OpenBLAS to :data:`THREADS` unless the user chose a count; say what holds it."""
    users = blas_threads_setting()
    if users is not None:
        return f"{users[0]}={users[1]}"
    os.environ.update(THREADS)
    if "numpy" not in sys.modules:
        return "ddouble"  # OpenBLAS reads the variable when numpy loads it
    # numpy's (and scipy's) OpenBLAS read the variables when they loaded: resize the pools.
    try:
        import threadpoolctl

        pools = threadpoolctl.ThreadpoolController().select(internal_api="openblas")
        pools.limit(limits=int(THREADS["OPENBLAS_NUM_THREADS"]))
        # A limit set outside a `with` block keeps this thread as OpenBLAS's only
        # controller (threadpoolctl ≥ 3.8); give that up, so a later limit from another
        # thread still takes effect.
        controller = getattr(threadpoolctl, "OpenBLASController", None)
        clear = getattr(controller, "clear_controlling_thread", None)
        if clear is not None:
            clear()
    except Exception as exc:  # an import must not fail over a thread count
        return f"not held: {type(exc).__name__}: {exc}"
    return "ddouble"


@cache
def pin() -> Pinning:
    """Set :data:`PINS` in the environment (each only if unset), once, where they apply,
    and :data:`THREADS` on every CPU."""
    late = tuple(m for m in _READ_BY if m in sys.modules)
    if os.environ.get(OPT_OUT, "") not in ("", "0"):
        return Pinning(late=late, reason=f"{OPT_OUT} is set")
    threads = _limit_threads()
    level = cpu_level()
    if level not in ("x86-64-v3", "x86-64-v4"):
        reason = f"CPU {level}: not x86-64 with AVX2 and FMA"
        return Pinning(late=late, reason=reason, threads=threads)
    values = {name: os.environ.setdefault(name, value) for name, value in PINS.items()}
    return Pinning(values=values, late=late, threads=threads)


def fingerprint() -> str:
    """One line saying which kernels this process runs: ``pinned x86-64-v3`` when every pin
    took effect with its value; ``partly pinned x86-64-v3 (…)`` naming what did not (a
    variable set to another value, a library loaded before ``ddouble``, an OpenBLAS thread
    count other than one); ``unpinned (…)``.
    It names settings, not the machine, so it can go into files compared byte for byte.
    It reports what was set, not what the libraries made of it."""
    done = pin()
    if not done.values:
        return f"unpinned ({done.reason})"
    notes = [f"{k}={v}" for k, v in done.values.items() if v != PINS[k]]
    notes += [f"{m} loaded before ddouble" for m in done.late]
    if done.threads != "ddouble" and done.threads.partition("=")[2] != "1":
        notes.append(f"BLAS threads {done.threads}")
    return ("partly pinned x86-64-v3 (" + "; ".join(notes) + ")") if notes else "pinned x86-64-v3"
