"""A control loop in the real-time scheduling class (``SCHED_FIFO``, Linux).

On a core it shares with other work, a loop that sleeps between its 2 ms ticks in the
normal class misses ticks by the percent (``benchmarks/README.md``, "A loop that waits for
its ticks"); in ``SCHED_FIFO`` it missed none.  :class:`RealtimePriority` puts the calling
thread in that class for a block and gives its class back afterwards; :func:`check` asks
the OS once, up front, so that a refusal is one line before anything starts.
"""

from __future__ import annotations

import os

from ddouble.io.config import check as check_field

#: The priorities ``SCHED_FIFO`` takes.
PRIORITY_RANGE = (1, 99)


class RealtimeUnavailable(RuntimeError):
    """The OS refused the real-time scheduling class (one line for the user)."""


def valid_priority(priority: object) -> bool:
    """True for an int in :data:`PRIORITY_RANGE` (a bool is not one)."""
    lo, hi = PRIORITY_RANGE
    return type(priority) is int and lo <= priority <= hi


def check_priority_field(cfg: object, name: str = "realtime_priority") -> None:
    """Validate a config's priority field (None, or 1-99), naming the field when it is not
    one (a :class:`~ddouble.io.config.ConfigError`)."""
    value = getattr(cfg, name)
    ok = value is None or valid_priority(value)
    check_field(ok, cfg, name, "None or an integer from 1 to 99", value)


def supported() -> bool:
    """True where the OS has the real-time class (Linux)."""
    return hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")


class RealtimePriority:
    """Context: the calling thread in ``SCHED_FIFO`` at ``priority`` (1-99), its class
    restored on exit.  ``None``: nothing changes.

    Threads and processes started inside inherit the class, so start them before.

    Raises:
        RealtimeUnavailable: on entry, when the OS refuses (no root, ``CAP_SYS_NICE`` or
            ``RLIMIT_RTPRIO``, or a container without a real-time budget).
    """

    def __init__(self, priority: int | None) -> None:
        self.priority = priority

    def __enter__(self) -> RealtimePriority:
        if self.priority is None:
            return self
        if not supported():
            raise RealtimeUnavailable("this OS has no SCHED_FIFO (drop the real-time priority)")
        self._before = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except PermissionError:
            raise RealtimeUnavailable(
                f"the OS refused SCHED_FIFO at priority {self.priority}: it needs root, "
                "CAP_SYS_NICE or an RLIMIT_RTPRIO at least that high (ulimit -r), and a "
                "real-time budget where it runs in a container (or drop the priority)"
            ) from None
        except OSError as exc:  # a sandbox without the call, or a kernel that refuses it
            raise RealtimeUnavailable(
                f"SCHED_FIFO at priority {self.priority} is not available here "
                f"({exc.strerror or exc}); drop the priority"
            ) from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self.priority is None:
            return
        policy, param = self._before
        os.sched_setscheduler(0, policy, param)


def current() -> str:
    """The calling thread's class as a name and priority, e.g. ``"SCHED_FIFO 50"`` or
    ``"SCHED_OTHER"`` (``"unknown"`` where the OS does not say)."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    policy = os.sched_getscheduler(0)
    if policy in (os.SCHED_FIFO, getattr(os, "SCHED_RR", None)):
        name = "SCHED_FIFO" if policy == os.SCHED_FIFO else "SCHED_RR"
        return f"{name} {os.sched_getparam(0).sched_priority}"
    return {os.SCHED_OTHER: "SCHED_OTHER"}.get(policy, f"policy {policy}")


def check(priority: int | None) -> None:
    """Ask for the class and give it back at once: a refusal raises
    :class:`RealtimeUnavailable` here, before a run starts."""
    with RealtimePriority(priority):
        pass
