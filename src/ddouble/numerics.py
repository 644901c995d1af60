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

It also sets ``OPENBLAS_NUM_THREADS=1`` (:data:`THREADS`), unless set, on every CPU (with
numpy already loaded, by resizing its OpenBLAS thread pool: threadpoolctl): the
controller's products are small (the largest, the MPC's BᵀB, has B at most 130 × 120),
and when the other cores are busy BLAS threads wait for each other.  Measured on the 2-vCPU machine with both cores busy, replaying
one recorded 4 s trot through the controller: the step p99 was 21 ms with OpenBLAS's
default threads against 1.5 ms with one, and the joint commands were bit-identical (a
GEMM's threads split its rows and columns, not its sums).  The thread count is therefore
not part of :func:`fingerprint`.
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
#: Thread counts set the same way (on every CPU; they change no result, only the waiting).
THREADS = {"OPENBLAS_NUM_THREADS": "1"}
#: Set to 1 to leave the kernels and threads to the libraries.
OPT_OUT = "DDOUBLE_NO_PIN"
#: The modules whose import reads the pins.
_READ_BY = ("numpy", "torch")


@dataclass(frozen=True)
class Pinning:
    """What :func:`pin` did: ``values`` (the variables as they stand, the user's included),
    ``late`` (modules already imported, on which the pins had no effect) and ``reason``
    (why nothing was pinned, or "")."""

    values: dict[str, str] = field(default_factory=dict)
    late: tuple[str, ...] = ()
    reason: str = ""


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


def _limit_threads() -> None:
    """Set :data:`THREADS` (each only if unset); where numpy is loaded already, its OpenBLAS
    read the variable at load, so its thread pool is set to one thread now (threadpoolctl)."""
    unset = "OPENBLAS_NUM_THREADS" not in os.environ
    for name, value in THREADS.items():
        os.environ.setdefault(name, value)
    if unset and "numpy" in sys.modules:
        from threadpoolctl import ThreadpoolController

        openblas = ThreadpoolController().select(internal_api="openblas")
        openblas.limit(limits=int(THREADS["OPENBLAS_NUM_THREADS"]))


@cache
def pin() -> Pinning:
    """Set :data:`PINS` in the environment (each only if unset), once, where they apply,
    and :data:`THREADS` on every CPU."""
    late = tuple(m for m in _READ_BY if m in sys.modules)
    if os.environ.get(OPT_OUT, "") not in ("", "0"):
        return Pinning(late=late, reason=f"{OPT_OUT} is set")
    _limit_threads()
    level = cpu_level()
    if level not in ("x86-64-v3", "x86-64-v4"):
        return Pinning(late=late, reason=f"CPU {level}: not x86-64 with AVX2 and FMA")
    values = {name: os.environ.setdefault(name, value) for name, value in PINS.items()}
    return Pinning(values=values, late=late)


def fingerprint() -> str:
    """One line saying which kernels this process runs: ``pinned x86-64-v3`` when every pin
    took effect with its value; ``partly pinned x86-64-v3 (…)`` naming what did not (a
    variable set to another value, a library loaded before ``ddouble``); ``unpinned (…)``.
    It names settings, not the machine, so it can go into files compared byte for byte.
    It reports what was set, not what the libraries made of it."""
    done = pin()
    if not done.values:
        return f"unpinned ({done.reason})"
    notes = [f"{k}={v}" for k, v in done.values.items() if v != PINS[k]]
    notes += [f"{m} loaded before ddouble" for m in done.late]
    return ("partly pinned x86-64-v3 (" + "; ".join(notes) + ")") if notes else "pinned x86-64-v3"
