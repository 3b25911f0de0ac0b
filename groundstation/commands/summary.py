"""The end-of-flight summary: the metrics over the track phase, and the loop timing.

Metrics: docs/metrics.md#control-quality.

Metrics come from groundstation.metrics.metrics_from_records (the same
function and JSON as ``sim``), with each sample weighted by its measured
period ``t_k - t_{k-1}`` (asynchronous flight). Jitter is the period error
``(t_k - t_{k-1}) - Ts`` of the tick start times over the whole flight.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from groundstation.flight.loop import FlightResult
from groundstation.metrics import RunMetrics
from groundstation.mission import Mission

logger = logging.getLogger(__name__)


def summary_table(mission: Mission, result: FlightResult, metrics: RunMetrics) -> Any:
    """A rich Table of the flight: per-axis ISE/E/J, N_s, compute, jitter, outcome."""
    from groundstation.commands.common import metrics_table

    outcome = (
        "completed"
        if result.completed
        else f"failsafe: {result.failsafe.reason.value}"
        if result.failsafe
        else "ended"
    )
    return metrics_table(
        metrics,
        title=f"{mission.name} · {metrics.controller} · {mission.command_mode.value} · {outcome}",
    )


def summary_lines(result: FlightResult, metrics: RunMetrics) -> list[str]:
    """The timing and counters below the table."""
    c = metrics.compute
    j = result.stats.jitter()
    cal = result.thrust_calibration
    calibration = (
        []
        if cal is None
        else [
            f"thrust calibration: {cal.status.value}, the vehicle gave {cal.raw_scale:.3f} x the "
            f"mapped thrust over the {cal.window_s:.2f} s hold, map scaled by {cal.scale:.3f}"
        ]
    )
    chk = result.thrust_map_check
    if chk is not None:
        calibration.append(
            f"thrust map check: the vehicle's motors reported {chk.ratio:.3f} x the mapped "
            f"thrust over the hold ({'ok' if chk.ok else 'the map does not match the firmware'})"
        )
    if math.isfinite(result.thrust_limit_n):
        v = result.motor_lag_gain
        lag = "not compensated" if math.isnan(v) else f"compensated (lead gain {v:.2f})"
        calibration.append(
            f"thrust: motor lag {lag}; at the {result.thrust_limit_n:.3f} N limit on "
            f"{result.stats.thrust_limited} track ticks"
        )
        box = result.z_input_bounds
        calibration.append(
            "z design: the paper's input box ±5 m/s²"
            if box is None
            else f"z design: input box [{box[0]:.2f}, {box[1]:.2f}] m/s² (the vehicle's thrust)"
        )
    return calibration + [
        f"track phase: {metrics.steps} steps over {metrics.duration_s:.2f} s, "
        f"N_s = {metrics.control_actions} control actions sent, overruns {metrics.overruns}",
        f"whole flight: {result.stats.control_actions} control actions, "
        f"{result.stats.overruns} overruns, {result.stats.skipped_deadlines} deadlines skipped, "
        f"{result.stats.setpoints_superseded} setpoints superseded",
        f"compute per cascade step (track): mean {c.mean_ms:.3f} ms, median {c.median_ms:.3f} ms, "
        f"p99 {c.p99_ms:.3f} ms, max {c.max_ms:.3f} ms, total {c.total_s:.3f} s",
        f"loop period error: median {j.median_ms:.3f} ms, p99 {j.p99_ms:.3f} ms, "
        f"max {j.max_ms:.3f} ms over {j.count} periods",
    ]
