"""Real-time priority for the flight process: a fixed-priority policy and locked memory.

``SCHED_FIFO`` (POSIX real-time, run-to-block at a fixed priority) puts the
process's threads ahead of every ordinary (``SCHED_OTHER``) process, so that
CPU-bound work elsewhere on the machine no longer delays the control thread's
wake-up at its deadline; ``mlockall(MCL_CURRENT | MCL_FUTURE)`` keeps its pages
in RAM so that no tick waits for a page fault.

Every thread of the process needs the policy, not only the control thread: they
share one interpreter lock, and a ``SCHED_OTHER`` thread that holds it when the
control thread wakes is preempted by the ordinary load (for a whole CFS slice,
or longer) while the control thread waits for the lock (priority inversion;
traced on the loaded 2-core machine: the log's flush thread, started before the
policy was taken, held it for 236 ms and the pose went stale). On Linux
``sched_setscheduler(0, …)`` applies to the calling thread only, and threads
started afterwards inherit it (cflib's packet threads, the log sidecar, a
simulated Crazyflie's physics thread); the threads that already exist (the
flight log's flusher, OpenBLAS's worker threads of numpy and scipy) are set one
by one through their thread ids (``/proc/self/task``).

Idle states: the kernel's PM QoS request ``/dev/cpu_dma_latency`` = 0 (held as long as
the file stays open, as ``cyclictest`` does) keeps an idle CPU out of the idle states
that take time to leave: it polls instead of halting, so a tick's wake-up does not
wait for the CPU to come back (and, on a virtual machine, the virtual CPU keeps its
physical core and its caches between ticks instead of handing them to the host).

Both need privileges (``CAP_SYS_NICE`` / an ``RLIMIT_RTPRIO`` above 0 for the
policy, ``CAP_IPC_LOCK`` / a large enough ``RLIMIT_MEMLOCK`` for the lock);
where they are refused the flight goes on at normal priority and the report
says which part was refused and how to permit it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
from dataclasses import dataclass

PRIORITY = 40  # of 1..99: below a PREEMPT_RT kernel's threaded interrupts (50): USB, radio
MCL_CURRENT = 1  # <sys/mman.h>
MCL_FUTURE = 2


@dataclass(frozen=True)
class RealtimeReport:
    """What :func:`enter_realtime` obtained."""

    policy: str  # "SCHED_FIFO", "SCHED_RR" or "SCHED_OTHER" (refused)
    priority: int  # 0 if refused
    memory_locked: bool
    problems: tuple[str, ...]  # what was refused, with the fix
    threads: int = 0  # threads of the process now under ``policy`` (the caller's included)
    idle_latency_held: bool = False  # /dev/cpu_dma_latency = 0 held (no deep idle states)

    def describe(self) -> str:
        got = (
            f"{self.policy} priority {self.priority} on {self.threads} thread(s)"
            if self.priority
            else "normal priority"
        )
        mem = "memory locked" if self.memory_locked else "memory not locked"
        text = f"real time: {got}, {mem}"
        if self.idle_latency_held:
            text += ", CPU idle exit latency held at 0 µs"
        return text + ("; " + "; ".join(self.problems) if self.problems else "")


def _set_policy(priority: int) -> tuple[str, int, str | None]:
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER", 0, "this system has no sched_setscheduler (Linux only)"
    last = ""
    for name in ("SCHED_FIFO", "SCHED_RR"):
        policy = getattr(os, name)
        try:
            top = os.sched_get_priority_max(policy)
            p = max(1, min(priority, top))
            os.sched_setscheduler(0, policy, os.sched_param(p))
            return name, p, None
        except OSError as exc:
            last = exc.strerror or str(exc)
    return (
        "SCHED_OTHER",
        0,
        f"SCHED_FIFO/SCHED_RR refused ({last}): run as root, grant CAP_SYS_NICE "
        "(setcap cap_sys_nice+ep on the Python binary) or raise the rtprio limit "
        "(ulimit -r 60; 'rtprio 60' in /etc/security/limits.conf)",
    )


def thread_ids() -> list[int]:
    """Native ids of this process's threads (Linux ``/proc/self/task``; else the caller's)."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [threading.get_native_id()]


def _set_threads(tids: list[int], policy: int, priority: int) -> tuple[int, str | None]:
    """Put the threads ``tids`` under ``policy`` at ``priority``: (how many, first refusal)."""
    done, refused = 0, None
    for tid in tids:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
            done += 1
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as exc:
            refused = refused or f"thread {tid}: {exc.strerror or exc}"
    return done, refused


def _lock_memory() -> str | None:
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        mlockall = libc.mlockall
    except (OSError, AttributeError):
        return "mlockall is not available on this system"
    if mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return None
    err = ctypes.get_errno()
    return (
        f"mlockall refused ({os.strerror(err)}): grant CAP_IPC_LOCK or raise the memlock "
        "limit (ulimit -l unlimited; 'memlock unlimited' in /etc/security/limits.conf)"
    )


def load_warning(load_average: float, cores: int) -> str | None:
    """The warning for a flight at normal priority on a loaded machine, or None.

    A 1-minute load average above the core count means runnable work waits for a CPU;
    an ordinary-priority control thread then wakes late by whole scheduler slices
    (tens of ms), the tick misses its deadline and the pose goes stale. ``--realtime``
    (:func:`enter_realtime`) puts the flight ahead of that load.
    """
    if load_average <= cores:
        return None
    return (
        f"the machine is loaded (load average {load_average:.1f} on {cores} cores): at "
        "normal priority the 100 Hz loop will wake late and may end in a stale-pose "
        "failsafe; close other programs or fly with --realtime"
    )


CPU_LATENCY_FILE = "/dev/cpu_dma_latency"
_latency_fd: int | None = None  # open while the PM QoS request holds


def _hold_idle_latency() -> str | None:
    """Request a CPU idle exit latency of 0 µs (PM QoS) until :func:`leave_realtime`."""
    global _latency_fd
    if _latency_fd is not None:
        return None
    try:
        fd = os.open(CPU_LATENCY_FILE, os.O_WRONLY)
    except FileNotFoundError:
        return None  # no PM QoS here: nothing to hold
    except OSError as exc:
        return (
            f"{CPU_LATENCY_FILE} not writable ({exc.strerror or exc}): run as root to keep "
            "the CPUs out of deep idle states"
        )
    try:
        os.write(fd, (0).to_bytes(4, "little", signed=True))
    except OSError as exc:
        os.close(fd)
        return f"{CPU_LATENCY_FILE} refused the request ({exc.strerror or exc})"
    _latency_fd = fd
    return None


def enter_realtime(priority: int = PRIORITY) -> RealtimeReport:
    """Take SCHED_FIFO (else SCHED_RR) at ``priority`` for every thread of the process (the
    caller's first; those started later inherit it), lock memory and hold the CPUs out of
    deep idle states, where permitted."""
    policy, prio, policy_problem = _set_policy(priority)
    threads = 0
    if prio:
        me = threading.get_native_id()
        others = [t for t in thread_ids() if t != me]
        done, refused = _set_threads(others, getattr(os, policy), prio)
        threads = 1 + done
        if refused is not None:
            policy_problem = (
                f"{len(others) - done} of the process's other threads kept normal priority "
                f"({refused}); they can hold the interpreter lock while the control thread waits"
            )
    mem_problem = _lock_memory()
    idle_problem = _hold_idle_latency()
    problems = tuple(p for p in (policy_problem, mem_problem, idle_problem) if p is not None)
    return RealtimeReport(
        policy, prio, mem_problem is None, problems, threads, _latency_fd is not None
    )


def promote_current_thread() -> str | None:
    """Put the calling thread one priority step above the process's other threads, and
    every other thread that runs at normal priority at the calling thread's priority.

    The threads started after :func:`enter_realtime` (cflib's, the log sidecar, a
    simulated Crazyflie's physics) inherit its policy and priority; at equal SCHED_FIFO
    priority a busy one is never preempted by the control thread when it wakes, so the
    control thread calls this once its helpers exist. A thread that still runs at
    normal priority (started by code that chose its own policy) is raised too: it
    shares the interpreter lock. A no-op when the thread does not run under
    SCHED_FIFO or SCHED_RR. Returns what was refused (None: all done).
    """
    if not hasattr(os, "sched_getscheduler"):
        return None
    policy = os.sched_getscheduler(0)
    if policy not in (os.SCHED_FIFO, os.SCHED_RR):
        return None
    p = os.sched_getparam(0).sched_priority
    me = threading.get_native_id()
    normal = []
    for tid in thread_ids():
        try:
            if tid != me and os.sched_getscheduler(tid) not in (os.SCHED_FIFO, os.SCHED_RR):
                normal.append(tid)
        except OSError:
            continue  # ended meanwhile
    _, refused = _set_threads(normal, policy, p)
    try:
        os.sched_setscheduler(
            0, policy, os.sched_param(min(p + 1, os.sched_get_priority_max(policy)))
        )
    except OSError as exc:
        refused = refused or f"the control thread: {exc.strerror or exc}"
    return None if refused is None else f"real time: not every thread raised ({refused})"


def leave_realtime() -> None:
    """Every thread back to SCHED_OTHER, memory unlocked, the idle-latency request dropped
    (tests and benchmarks that fly twice in one process)."""
    global _latency_fd
    if _latency_fd is not None:
        os.close(_latency_fd)
        _latency_fd = None
    if hasattr(os, "sched_setscheduler"):
        _set_threads(thread_ids(), os.SCHED_OTHER, 0)
    name = ctypes.util.find_library("c")
    try:
        ctypes.CDLL(name, use_errno=True).munlockall()
    except (OSError, AttributeError):
        pass
