"""Why a real-time flight's tick starts late: a kernel trace of one ``fly --realtime`` flight.

``python -m benchmarks realtime_trace [MISSION] [--load 2] [--late-ms 1]`` (Linux, root:
the kernel's tracefs)

Flies MISSION (default: the lab lemniscate) with ``groundstation fly --uri mock://0
--realtime`` beside ``--load`` busy loops while the kernel records scheduler switches and
wake-ups, the sleep timers (``hrtimer_wakeup``) and the local timer interrupts. The flight
runs in a child interpreter whose two flight clocks (``MonotonicClock``, the simulated
Crazyflie's ``SimWallClock``) write a marker into the trace whenever a sleep returns more
than ``--late-ms`` after its deadline. Each such late wake-up of the control thread is then
taken apart on the trace clock (``mono``, the flight's ``time.monotonic``):

- ``timer``: the sleep's timer expired late. ``silence``: that CPU took no timer interrupt
  at all from its last one before the deadline to the one that ran the expired timer (nan:
  it took some in between). A silence of one tick period (1/HZ) means the timer's own
  interrupt never came and the next periodic tick ran it; a longer one, that the CPU did
  not run at all (the hypervisor had taken it: ``steal`` in ``realtime_load``);
- ``runq``: woken on time, but the CPU was not given to it (the task before it is named;
  on a kernel without preemption a kernel thread keeps the CPU until it yields);
- ``blocked``: it ran, then waited for the interpreter lock (the threads that woke it are
  named: the holder hands the lock over);
- ``no-sleep``: it was not asleep at the deadline (the previous tick ran long).

Numbers and names only; nothing is asserted. The trace settings are restored afterwards.
"""

from __future__ import annotations

import argparse
import ast
import collections
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

TRACING = Path("/sys/kernel/tracing")
BUSY = "while True:\n    pass\n"
CHILD = """
import os, sys, threading
from groundstation.core import clock as core_clock
from groundstation.drivers.mock import clock as sim_clock
marker = os.open("/sys/kernel/tracing/trace_marker", os.O_WRONLY)
late_s = {late_s}
named = []

def mark(clock, deadline):
    late = clock.now() - deadline
    if late > late_s:
        os.write(marker, f"LATE {{late * 1e3:.3f}} ms\\n".encode())
    if not named and os.sched_getscheduler(0) != os.SCHED_OTHER:
        named.append(1)  # once the flight's threads exist: their names for the report
        os.write(marker, ("THREADS " + repr(
            [(t.name, t.native_id) for t in threading.enumerate()])).encode() + b"\\n")

for cls in (core_clock.MonotonicClock, sim_clock.SimWallClock):
    def sleep_until(self, t, _inner=cls.sleep_until):
        _inner(self, t)
        mark(self, t)
    cls.sleep_until = sleep_until
os.write(marker, f"FLYSTART {{threading.get_native_id()}}\\n".encode())
from groundstation.cli import app
sys.argv = ["groundstation", "fly", *sys.argv[1:]]
app()
"""
LINE = re.compile(r"^\s*(.+?)-(\d+)\s+\[(\d+)\]\s+\S+\s+([\d.]+): (\w+): (.*)$")
FIELD = re.compile(r"(\w+)=(\S+)")


@dataclass(frozen=True)
class Event:
    t: float  # [s, trace clock mono]
    pid: int  # the task running when it was recorded
    cpu: int
    kind: str
    text: str
    fields: dict


@dataclass(frozen=True)
class Late:
    late_ms: float
    timer_late_ms: float  # timer interrupt after the deadline (nan: not asleep)
    tick_gap_ms: float  # that CPU's silence up to the interrupt that ran the timer (nan: none)
    runq_ms: float
    blocked_ms: float
    cause: str
    wakers: tuple[str, ...]
    before: tuple[str, ...]  # tasks switched out for it


def _write(name: str, value: str) -> None:
    (TRACING / name).write_text(value + "\n")


def _read(name: str) -> str:
    return (TRACING / name).read_text().strip()


def _symbol(name: str) -> str:
    for line in Path("/proc/kallsyms").read_text().splitlines():
        addr, _, sym = line.split()[:3]
        if sym == name:
            return "0x" + addr
    raise SystemExit(f"{name} not in /proc/kallsyms (run as root)")


def _trace(mission: str, load: int, late_ms: float) -> tuple[str, str]:
    if not (TRACING / "trace").exists():
        subprocess.run(["mount", "-t", "tracefs", "nodev", str(TRACING)], check=True)
    wakeup = _symbol("hrtimer_wakeup")
    saved = {n: _read(n).split()[0] for n in ("trace_clock", "buffer_size_kb")}
    saved["trace_clock"] = re.search(r"\[(\w+)\]", saved["trace_clock"]).group(1)
    filters = {
        "sched/sched_switch": 'prev_prio < 100 || next_prio < 100 || prev_comm == "python" '
        '|| next_comm == "python"',
        "sched/sched_wakeup": 'prio < 100 || comm == "python"',
        "timer/hrtimer_start": f"function == {wakeup}",
        "timer/hrtimer_expire_entry": f"function == {wakeup}",
    }
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(load)]
    try:
        _write("tracing_on", "0")
        _write("trace_clock", "mono")
        _write("buffer_size_kb", "30000")
        _write("trace", "")
        for event, f in filters.items():
            _write(f"events/{event}/filter", f)
        wanted = [*(e.replace("/", ":") for e in filters), "irq_vectors:local_timer_entry"]
        _write("set_event", " ".join(wanted))
        _write("tracing_on", "1")
        with tempfile.TemporaryDirectory(prefix="gs-rt-trace-") as tmp:
            child = CHILD.format(late_s=late_ms / 1e3)
            cmd = [sys.executable, "-c", child, mission, "--uri", "mock://0", "--realtime"]
            cmd += ["--log", str(Path(tmp) / "flight.mcap")]
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        _write("tracing_on", "0")
        text = (TRACING / "trace").read_text()
    finally:
        for p in busy:
            p.kill()
            p.wait()
        _write("tracing_on", "0")
        _write("set_event", "")
        for event in filters:
            _write(f"events/{event}/filter", "0")
        _write("trace", "")
        for name, value in saved.items():
            _write(name, value)
    summary = [ln for ln in proc.stdout.splitlines() + proc.stderr.splitlines() if ln]
    said = "\n".join(
        ln
        for ln in summary
        if ln.startswith(("real time:", "whole flight", "loop period", "error"))
    )
    return text, f"exit {proc.returncode}\n{said}"


def _parse(text: str) -> tuple[list[Event], int, dict[int, str]]:
    events, main, names = [], -1, {}
    for line in text.splitlines():
        m = LINE.match(line)
        if not m:
            continue
        _, pid, cpu, t, kind, rest = m.groups()
        fields = dict(FIELD.findall(rest)) if kind != "tracing_mark_write" else {}
        events.append(Event(float(t), int(pid), int(cpu), kind, rest, fields))
        if kind == "tracing_mark_write" and rest.startswith("FLYSTART"):
            main = int(rest.split()[1])
        if kind == "tracing_mark_write" and rest.startswith("THREADS"):
            names.update({tid: name for name, tid in ast.literal_eval(rest[8:])})
    return events, main, names


def _late_wakeups(events: list[Event], main: int, names: dict[int, str]) -> list[Late]:
    me = str(main)
    out = []
    lo = 0
    for i, e in enumerate(events):
        if not (e.kind == "tracing_mark_write" and e.text.startswith("LATE")):
            continue
        late = float(e.text.split()[1]) / 1e3
        deadline = e.t - late
        while events[lo].t < deadline - 0.012:
            lo += 1
        window = events[lo:i]
        sleep = next(
            (
                x
                for x in reversed(window)
                if x.kind == "hrtimer_start"
                and x.pid == main
                and abs(int(x.fields["expires"]) / 1e9 - deadline) < 3e-4
            ),
            None,
        )
        fire, gap = None, float("nan")
        if sleep is not None:
            fire = next(
                (
                    x
                    for x in window
                    if x.t >= sleep.t
                    and x.kind == "hrtimer_expire_entry"
                    and x.fields["hrtimer"] == sleep.fields["hrtimer"]
                ),
                None,
            )
            if fire is not None:
                # the CPU's interrupts from its last one before the deadline to the firing one
                ticks = [
                    x.t
                    for x in events[max(0, lo - 50_000) : i]
                    if x.kind == "local_timer_entry"
                    and x.cpu == fire.cpu
                    and deadline - 0.02 < x.t < fire.t - 1e-5
                ]
                before_deadline = [t for t in ticks if t <= deadline]
                if before_deadline and not any(t > deadline for t in ticks):
                    gap = (fire.t - before_deadline[-1]) * 1e3
        begin = fire.t if fire is not None else deadline
        state, mark = ("waking" if fire is not None else "unknown"), begin
        runq = blocked = 0.0
        wakers: list[str] = []
        before: list[str] = []
        for x in window:
            if x.t < begin:
                continue
            f = x.fields
            if x.kind == "sched_wakeup" and f.get("pid") == me:
                if state == "blocked":
                    blocked += x.t - mark
                    wakers.append(names.get(x.pid, f"pid {x.pid}"))
                state, mark = "waking", x.t
            elif x.kind == "sched_switch" and f.get("next_pid") == me:
                if state in ("waking", "preempted"):
                    runq += x.t - mark
                before.append(f"{f.get('prev_comm')}/{f.get('prev_pid')}")
                state, mark = "running", x.t
            elif x.kind == "sched_switch" and f.get("prev_pid") == me:
                sleeping = f.get("prev_state", "")[:1] in ("S", "D")
                state, mark = ("blocked" if sleeping else "preempted"), x.t
        timer_late = (fire.t - deadline) if fire is not None else float("nan")
        if fire is not None and timer_late > 0.5 * late:
            cause = "timer"
        elif blocked > 0.5 * late:
            cause = "blocked"
        elif runq > 0.5 * late:
            cause = "runq"
        else:
            cause = "no-sleep" if sleep is None else "other"
        out.append(
            Late(
                late * 1e3,
                timer_late * 1e3,
                gap,
                runq * 1e3,
                blocked * 1e3,
                cause,
                tuple(wakers),
                tuple(before),
            )
        )
    return out


def _tick_gaps(events: list[Event]) -> str:
    last: dict[int, float] = {}
    gaps: dict[int, list[float]] = collections.defaultdict(list)
    for e in events:
        if e.kind == "local_timer_entry":
            if e.cpu in last:
                gaps[e.cpu].append((e.t - last[e.cpu]) * 1e3)
            last[e.cpu] = e.t
    return "; ".join(
        f"cpu{c}: {len(g)} timer interrupts, gaps > 6 ms: {sum(x > 6 for x in g)}, "
        f"max {max(g):.1f} ms"
        for c, g in sorted(gaps.items())
        if g
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default="missions/lab_lemniscate_eic.toml")
    ap.add_argument("--load", type=int, default=2, help="CPU-bound processes beside the flight")
    ap.add_argument("--late-ms", type=float, default=1.0, help="report wake-ups later than this")
    args = ap.parse_args(argv)
    if os.geteuid() != 0:
        raise SystemExit("realtime_trace needs root (the kernel's tracefs)")
    print(
        f"cores: {os.cpu_count()}, load average before: {os.getloadavg()[0]:.2f}, "
        f"busy loops: {args.load}"
    )
    text, said = _trace(args.mission, args.load, args.late_ms)
    print(said)
    events, main_tid, names = _parse(text)
    lates = _late_wakeups(events, main_tid, names)
    print(f"control thread {main_tid}; {len(lates)} wake-ups later than {args.late_ms:g} ms")
    print(
        f"{'late':>8} {'timer late':>10} {'silence':>8} {'run queue':>9} {'lock wait':>9}  "
        "cause     woken by / switched out for it"
    )
    for r in lates:
        print(
            f"{r.late_ms:8.3f} {r.timer_late_ms:10.3f} {r.tick_gap_ms:8.3f} {r.runq_ms:9.3f} "
            f"{r.blocked_ms:9.3f}  {r.cause:9s} {', '.join(r.wakers) or '-'} / "
            f"{', '.join(r.before[:2]) or '-'}"
        )
    print("by cause:", dict(collections.Counter(r.cause for r in lates)))
    print("timer interrupts:", _tick_gaps(events))


if __name__ == "__main__":
    main()
