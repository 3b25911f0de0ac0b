"""fly --realtime's policy and memory lock: every thread of the process, or a clear refusal.

Each case runs in its own interpreter: a scheduling policy set here would stay on the
pytest process (and on its other threads) for the rest of the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = [
    pytest.mark.serial,  # depends on the wall clock (tests/conftest.py)
    pytest.mark.skipif(
        not hasattr(os, "sched_setscheduler") or not os.path.isdir("/proc/self/task"),
        reason="Linux scheduling policies",
    ),
]

_POLICIES = (
    "import os\nNAMES = {os.SCHED_OTHER: 'OTHER', os.SCHED_FIFO: 'FIFO', os.SCHED_RR: 'RR'}\n"
)


def _run(body: str) -> dict:
    script = _POLICIES + textwrap.dedent(body)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


_THREADS = """
import json, threading
from groundstation.flight.realtime import (
    enter_realtime, leave_realtime, promote_current_thread, thread_ids,
)

def policies():
    return {t: (NAMES[os.sched_getscheduler(t)], os.sched_getparam(t).sched_priority)
            for t in thread_ids()}

stop = threading.Event()
before = threading.Thread(target=stop.wait)  # like the log's flusher: exists before
before.start()
report = enter_realtime()
after = threading.Thread(target=stop.wait)  # like cflib's threads: started after
after.start()
entered = policies()
refused = promote_current_thread()
promoted = policies()
leave_realtime()
left = policies()
stop.set()
print(json.dumps({
    "policy": report.policy, "priority": report.priority, "threads": report.threads,
    "problems": report.problems, "main": threading.get_native_id(),
    "before": before.native_id, "after": after.native_id,
    "entered": entered, "promoted": promoted, "left": left, "refused": refused,
}))
"""


def test_every_thread_gets_the_policy_and_the_control_thread_one_step_above():
    out = _run(_THREADS)
    if out["priority"] == 0:
        pytest.skip(f"real-time policy not permitted here: {out['problems']}")
    p = out["priority"]
    main, before, after = (str(out[k]) for k in ("main", "before", "after"))
    # the thread that existed before enter_realtime was set by its id, the later one inherited
    assert out["entered"][before] == [out["policy"][6:], p]
    assert out["entered"][after] == [out["policy"][6:], p]
    assert all(v == [out["policy"][6:], p] for v in out["entered"].values())
    assert out["threads"] == len(out["entered"]) - 1  # all but `after`, started later
    assert out["refused"] is None
    assert out["promoted"][main] == [out["policy"][6:], p + 1]
    assert all(v[1] == p for t, v in out["promoted"].items() if t != main)
    assert all(v == ["OTHER", 0] for v in out["left"].values())


def test_a_thread_at_normal_priority_is_raised_when_the_loop_starts():
    out = _run(
        """
        import json, threading
        from groundstation.flight.realtime import enter_realtime, promote_current_thread
        report = enter_realtime()
        ready, stop = threading.Event(), threading.Event()
        def own_policy():  # a library thread that chose SCHED_OTHER for itself
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            ready.set()
            stop.wait()
        t = threading.Thread(target=own_policy)
        t.start()
        ready.wait()
        was = NAMES[os.sched_getscheduler(t.native_id)]
        refused = promote_current_thread()
        now = NAMES[os.sched_getscheduler(t.native_id)]
        stop.set()
        print(json.dumps({"priority": report.priority, "problems": report.problems,
                          "was": was, "now": now, "refused": refused}))
        """
    )
    if out["priority"] == 0:
        pytest.skip(f"real-time policy not permitted here: {out['problems']}")
    assert (out["was"], out["now"], out["refused"]) == ("OTHER", "FIFO", None)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to become an unprivileged user")
def test_refused_without_privileges_says_what_and_how():
    out = _run(
        """
        import ctypes, ctypes.util, json, resource
        from groundstation.flight.realtime import enter_realtime, promote_current_thread
        ctypes.CDLL(ctypes.util.find_library("c"))  # loaded while the files are readable
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))
        os.setgid(65534)
        os.setuid(65534)  # nobody: no CAP_SYS_NICE, no CAP_IPC_LOCK
        r = enter_realtime()
        print(json.dumps({"policy": r.policy, "priority": r.priority, "locked": r.memory_locked,
                          "text": r.describe(), "promote": promote_current_thread(),
                          "mine": NAMES[os.sched_getscheduler(0)]}))
        """
    )
    assert (out["policy"], out["priority"], out["locked"]) == ("SCHED_OTHER", 0, False)
    assert out["mine"] == "OTHER" and out["promote"] is None
    text = out["text"]
    assert text.startswith("real time: normal priority, memory not locked; ")
    assert "CAP_SYS_NICE" in text and "rtprio" in text
    assert "CAP_IPC_LOCK" in text and "memlock" in text


def test_a_loaded_machine_is_named_with_the_fix_only_above_the_core_count():
    from groundstation.flight.realtime import load_warning

    assert load_warning(2.0, 2) is None
    text = load_warning(7.3, 2)
    assert text is not None and "7.3 on 2 cores" in text and "--realtime" in text


def test_a_flight_at_normal_priority_on_a_loaded_machine_warns_and_logs_it(monkeypatch):
    from groundstation.flight import mission_run

    class Writer:
        metadata: dict[str, dict[str, str]] = {}

        def add_metadata(self, name, data):
            self.metadata[name] = data

    said: list[str] = []
    writer = Writer()
    monkeypatch.setattr(os, "getloadavg", lambda: (9.0, 9.0, 9.0))
    mission_run._warn_if_loaded(writer, said.append, ["mock://0?lockstep=1"])
    assert said == []  # simulated time waits for the loop
    mission_run._warn_if_loaded(writer, said.append, ["mock://0", "mock://1?lockstep=1"])
    assert said and said[0].startswith("warning: the machine is loaded (load average 9.0")
    assert writer.metadata["load_warning"]["text"] in said[0]
    monkeypatch.setattr(os, "getloadavg", lambda: (0.1, 0.1, 0.1))
    said.clear()
    mission_run._warn_if_loaded(Writer(), said.append, ["mock://0"])
    assert said == []


@pytest.mark.skipif(
    os.geteuid() != 0 or not os.path.exists("/dev/cpu_dma_latency"), reason="PM QoS, root"
)
def test_the_cpu_idle_latency_is_held_at_zero_until_leaving():
    out = _run(
        """
        import json
        from groundstation.flight.realtime import enter_realtime, leave_realtime

        def latency():
            fd = os.open("/dev/cpu_dma_latency", os.O_RDONLY)
            try:
                return int.from_bytes(os.read(fd, 4), "little", signed=True)
            finally:
                os.close(fd)

        r = enter_realtime()
        held, text = latency(), r.describe()
        leave_realtime()
        print(json.dumps({"flag": r.idle_latency_held, "held": held, "text": text}))
        """
    )
    assert out["flag"] is True and out["held"] == 0
    assert "CPU idle exit latency held at 0 µs" in out["text"]
