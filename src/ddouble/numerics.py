"""Pinned numerical code paths: the same bits from one x86-64 CPU to the next.

OpenBLAS, numpy, PyTorch, oneDNN and MKL each pick their kernels by the CPU they find
(OpenBLAS: its Haswell kernels on an AMD EPYC, its SkylakeX kernels on an AVX-512 Xeon).
Kernels of different widths add in different orders, so their results differ in the last
bits; the controller runs closed loop, so those bits grow into a different trajectory.
Measured on the benchmark suite: re-collected on an AMD EPYC (AVX2), the PyBullet and
MuJoCo trials no longer had the checksums of the same trials collected on another machine
in an earlier session (the shipped model's scores agreed to about 1e-7 on PyBullet; in
MuJoCo the turning tiles' FR MAE moved from 21.6 to 21.0 %), and the README's picture
differed by 1–2 grey levels in a few pixels.  On one machine, forcing OpenBLAS from its
Haswell to its Sandybridge kernels changed 50 of a walk log's 80 columns.

:func:`pin` therefore chooses the kernels for them: the AVX2 + FMA level (x86-64-v3),
which every x86-64 CPU of the last decade has, by setting, unless already set,

* ``OPENBLAS_CORETYPE=Haswell`` (numpy's and scipy's OpenBLAS),
* ``NPY_DISABLE_CPU_FEATURES=X86_V4 AVX512_ICL AVX512_SPR`` (numpy's own SIMD loops),
* ``ATEN_CPU_CAPABILITY=avx2``, ``ONEDNN_MAX_CPU_ISA=AVX2`` and ``MKL_CBWR=AVX2``
  (PyTorch's kernels, its oneDNN convolutions and its MKL).

They are read when those libraries load, so :func:`pin` runs when ``ddouble`` is first
imported and has no effect on a library already imported by then (:func:`fingerprint`
says so).  On other CPUs (no AVX2 or FMA, or not x86-64) nothing is set.  A variable the
user set is left as it is.  What remains CPU-dependent is not known to be: oneDNN's and
MKL's blocking may still follow the cache sizes, which this project cannot pin.
"""

from __future__ import annotations

import os
import platform
import sys
from functools import cache

#: The variables :func:`pin` sets, and their values.
PINS = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "AVX2",
}
#: The libraries the pins act on, by the module whose import loads them.
_LOADED_BY = {
    "numpy": ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES"),
    "torch": ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_CBWR"),
}
_state: dict[str, object] = {}


@cache
def _cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (Linux ``/proc/cpuinfo``; empty elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def cpu_model() -> str:
    """The CPU's model name, or the platform's processor string."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_level() -> str:
    """The CPU's x86-64 level as the pins see it: ``x86-64-v4`` (AVX-512), ``x86-64-v3``
    (AVX2 and FMA), or ``other`` (older, or not x86-64)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "other"
    flags = _cpu_flags()
    if not {"avx2", "fma"} <= flags:
        return "other"
    return "x86-64-v4" if "avx512f" in flags else "x86-64-v3"


def applies() -> bool:
    """Whether the pins apply here: an x86-64 CPU with AVX2 and FMA."""
    return cpu_level() != "other"


def pin() -> None:
    """Set :data:`PINS` in the environment (each only if unset), once, where they apply."""
    if _state:
        return
    late = sorted(m for m in _LOADED_BY if m in sys.modules)
    chosen: dict[str, str] = {}
    if applies():
        for name, value in PINS.items():
            chosen[name] = os.environ.setdefault(name, value)
    _state.update(applied=bool(chosen), values=chosen, late=late)


def fingerprint() -> str:
    """One line saying which numerical code paths this process runs: ``pinned x86-64-v3``
    when every pin took effect with its default value, otherwise what differs (unpinned,
    a library loaded before ``ddouble``, a variable set to another value).  It depends on
    the settings only, not on the machine's name, so it can go into reproducible files."""
    pin()
    if not _state["applied"]:
        return "unpinned (not an x86-64 CPU with AVX2 and FMA)"
    values: dict[str, str] = _state["values"]  # type: ignore[assignment]
    notes = [f"{k}={v}" for k, v in values.items() if v != PINS[k]]
    for module in _state["late"]:  # type: ignore[union-attr]
        notes.append(f"{module} loaded before ddouble (its pins did not apply)")
    return "pinned x86-64-v3" + (f" ({'; '.join(notes)})" if notes else "")
