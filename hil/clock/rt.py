"""Real-time helpers for one loop thread: SCHED_FIFO, CPU pinning, timer slack, frozen gc, timerfd.

`realtime_thread(...)` is a context manager that asks the kernel for what a
fixed-period loop wants and undoes it on exit, so a process can run several
loops (tests, benchmarks) and keep working afterwards.  Whatever is not granted
is reported once in `RtReport.notes` instead of failing: the loop still runs,
only less precisely.  All calls act on the *calling thread* (Linux applies
``sched_setscheduler(0, …)``, ``sched_setaffinity(0, …)`` and
``PR_SET_TIMERSLACK`` per thread); gc is process-wide.

`TimerFd` is a CLOCK_MONOTONIC timerfd (via ctypes) armed with an absolute
expiry, the kernel-timer alternative to ``time.sleep``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

from hil.errors import ConfigError

_CLOCK_MONOTONIC = 1
_TFD_CLOEXEC = 0o2000000
_TFD_TIMER_ABSTIME = 1
_PR_SET_PDEATHSIG = 1
_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class RtReport:
    """What `realtime_thread` obtained; `notes` says what was asked for and not granted, and why."""

    fifo_priority: int | None
    cpu: int | None
    timer_slack_ns: int | None
    gc_frozen: bool
    notes: tuple[str, ...]


def _load_libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


_LIBC = _load_libc()


def signal_when_parent_exits(parent_pid: int, signum: int) -> None:
    """Have the kernel send `signum` to this process when its parent exits, even by SIGKILL
    (Linux ``prctl(PR_SET_PDEATHSIG)``); sent at once if `parent_pid` is already gone (not our parent).

    A ConfigError where the kernel offers no such thing, so a caller that relies on it knows.
    """
    if _LIBC is None or _LIBC.prctl(_PR_SET_PDEATHSIG, signum, 0, 0, 0) != 0:
        err = ctypes.get_errno() if _LIBC is not None else 0
        raise ConfigError("--parent-pid", f"cannot ask the kernel to follow the parent: {os.strerror(err) if err else 'no libc'}")
    if os.getppid() != parent_pid:  # it exited before the request was in place
        os.kill(os.getpid(), signum)


def allowed_cpus() -> frozenset[int]:
    """CPUs the calling thread may run on (empty where the platform cannot tell)."""
    try:
        return frozenset(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return frozenset()


def check_cpu(cpu: int | None) -> None:
    """Raise `ConfigError` if `cpu` is set and not one this process may run on."""
    if cpu is None:
        return
    allowed = allowed_cpus()
    if cpu not in allowed:
        raise ConfigError(
            "scheduler.cpu",
            f"CPU {cpu} is not available to this process (allowed: {sorted(allowed) or 'unknown'})",
            "pick one of the allowed CPUs or leave cpu unset",
        )


def check_fifo_priority(priority: int) -> None:
    """Raise `ConfigError` if `priority` is outside the SCHED_FIFO range (1..99 on Linux)."""
    low, high = 1, 99
    if hasattr(os, "sched_get_priority_min"):
        low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not low <= priority <= high:
        raise ConfigError("scheduler.fifo_priority", f"{priority} is outside SCHED_FIFO's range {low}..{high}")


def _enter_fifo(stack: ExitStack, priority: int, notes: list[str]) -> int | None:
    if not hasattr(os, "SCHED_FIFO"):
        notes.append("SCHED_FIFO does not exist on this platform: running under the normal scheduler")
        return None
    previous_policy = os.sched_getscheduler(0)
    previous_param = os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        notes.append(
            "SCHED_FIFO not permitted: running under the normal scheduler, wake-ups will be later "
            "(run as root, or grant CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf)"
        )
        return None
    except OSError as exc:
        notes.append(f"SCHED_FIFO refused ({exc.strerror}): running under the normal scheduler")
        return None
    stack.callback(os.sched_setscheduler, 0, previous_policy, previous_param)
    return priority


def _enter_affinity(stack: ExitStack, cpu: int, notes: list[str]) -> int | None:
    try:
        previous = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError) as exc:
        notes.append(f"cannot pin to CPU {cpu} ({exc}): the thread may migrate between CPUs")
        return None
    stack.callback(os.sched_setaffinity, 0, previous)
    return cpu


def _enter_timer_slack(stack: ExitStack, slack_ns: int, notes: list[str]) -> int | None:
    if _LIBC is None or not hasattr(_LIBC, "prctl"):
        notes.append("prctl unavailable: timer slack left at the kernel default (about 50 µs)")
        return None
    previous = _LIBC.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    if previous < 0 or _LIBC.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) != 0:
        notes.append(f"PR_SET_TIMERSLACK failed ({os.strerror(ctypes.get_errno())}): timer slack left as it was")
        return None
    stack.callback(_LIBC.prctl, _PR_SET_TIMERSLACK, ctypes.c_ulong(previous), 0, 0, 0)
    return slack_ns


def _enter_frozen_gc(stack: ExitStack) -> None:
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()

    def restore() -> None:
        gc.unfreeze()
        if was_enabled:
            gc.enable()

    stack.callback(restore)


@contextmanager
def realtime_thread(
    *,
    fifo_priority: int | None,
    cpu: int | None,
    timer_slack_ns: int | None,
    freeze_gc: bool,
) -> Iterator[RtReport]:
    """Apply SCHED_FIFO at `fifo_priority`, pinning to `cpu`, `timer_slack_ns` and a frozen,
    disabled gc (each when not None/False) to the calling thread; restore all on exit."""
    notes: list[str] = []
    with ExitStack() as stack:
        granted_priority = None if fifo_priority is None else _enter_fifo(stack, fifo_priority, notes)
        granted_cpu = None if cpu is None else _enter_affinity(stack, cpu, notes)
        granted_slack = None if timer_slack_ns is None else _enter_timer_slack(stack, timer_slack_ns, notes)
        if freeze_gc:
            _enter_frozen_gc(stack)
        yield RtReport(granted_priority, granted_cpu, granted_slack, freeze_gc, tuple(notes))


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def timerfd_unavailable_reason() -> str | None:
    """None when `TimerFd` works here, else why not."""
    if _LIBC is None or not hasattr(_LIBC, "timerfd_create"):
        return "libc has no timerfd_create (timerfd is Linux-only)"
    if "CLOCK_MONOTONIC" not in time.get_clock_info("perf_counter").implementation:
        return "time.perf_counter is not CLOCK_MONOTONIC here, so its deadlines cannot arm a timerfd"
    return None


class TimerFd:
    """A CLOCK_MONOTONIC timerfd; `sleep_until_ns(t)` blocks until perf_counter_ns() ≥ t (plus kernel latency)."""

    def __init__(self) -> None:
        reason = timerfd_unavailable_reason()
        if reason is not None:
            raise OSError(reason)
        self._fd = _LIBC.timerfd_create(_CLOCK_MONOTONIC, _TFD_CLOEXEC)
        if self._fd < 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"timerfd_create: {os.strerror(errno)}")
        self._spec = _Itimerspec()
        self._spec_ref = ctypes.byref(self._spec)
        # a view into _spec, made once: each `_spec.it_value` access builds a new ctypes object
        self._value = self._spec.it_value
        self._settime = _LIBC.timerfd_settime

    def sleep_until_ns(self, t_ns: int) -> None:
        """Arm the timer at absolute CLOCK_MONOTONIC time `t_ns` and wait for it (returns at once if past)."""
        self._value.tv_sec, self._value.tv_nsec = divmod(t_ns, _NS_PER_S)
        if self._settime(self._fd, _TFD_TIMER_ABSTIME, self._spec_ref, None) != 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"timerfd_settime: {os.strerror(errno)}")
        os.read(self._fd, 8)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> TimerFd:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
