"""Step times of flight logs per phase: the cascade step and, per axis, the QP stages.

``python -m benchmarks flight_phases LOG.mcap [LOG.mcap ...]``: for each log, per flight
phase (take-off, go-to, track, land), the cascade step's compute time as the loop recorded
it (``StepRecord.compute_s``: the whole tick's work, all axes and the send) as median, p99
and max; then per phase and axis the controller's own step time (``solve_time_s``) and, for
MPC and MPCMB, how many steps ended at each QP stage (unconstrained, input boxes, full),
their statuses, the daqp iterations and the steps that reached their budget. Used to find
where an MPC flight's time goes (benchmarks/results/swarm.md#mpc-in-flight); a log of
``groundstation fly MISSION --uri 'mock://0?lockstep=1' --log LOG.mcap`` is the input.
Prints numbers only.
"""

from __future__ import annotations

import argparse
import collections
import os

import numpy as np

from groundstation.flightlog.reader import read_flight_log


def _stats(values: list[float]) -> str:
    v = np.asarray(values)
    return f"median {np.median(v):7.3f}  p99 {np.percentile(v, 99):7.3f}  max {v.max():7.3f} ms"


def report(path: str) -> None:
    log = read_flight_log(path)
    run = log.run
    print(f"{path}: {run.get('mission')} · {run.get('controller')} · {run.get('uri')}")
    steps = [s for s in log.steps if s.axes]
    phases = list(dict.fromkeys(s.phase for s in steps))
    for phase in phases:
        mine = [s for s in steps if s.phase == phase]
        cascade = _stats([s.compute_s * 1e3 for s in mine])
        print(f"  {phase:<8} {len(mine):5d} steps  cascade {cascade}")
        for i, a in enumerate(mine[0].axes):
            outs = [s.axes[i].output for s in mine]
            line = f"    {a.axis.value}  axis {_stats([o.solve_time_s * 1e3 for o in outs])}"
            qps = [o.qp for o in outs if o.qp is not None]
            if qps:
                stages = collections.Counter(q.stage.name.lower() for q in qps)
                status = collections.Counter(o.status.value for o in outs)
                its = [q.iterations for q in qps]
                line += (
                    f"  stages {dict(stages)}  status {dict(status)}  daqp iterations "
                    f"total {sum(its)} max {max(its)}  budget hit {sum(q.budget_hit for q in qps)}"
                )
            print(line)


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks flight_phases", description=__doc__)
    ap.add_argument("logs", nargs="+", help="flight logs (MCAP)")
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"cores {os.cpu_count()}, 1-min load average now {load:.1f} (not the flights' own)")
    for path in args.logs:
        report(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
