"""``groundstation logs info|verify|recover LOG``: inspect, check and repair flight logs."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.commands.common import handle_errors
from groundstation.core.errors import LogFileError, UserInputError
from groundstation.flightlog.writer import EVENT_SOURCE

logger = logging.getLogger(__name__)

logs_app = typer.Typer(
    help="Flight logs (MCAP): info (summary and metrics), verify (integrity), recover (repair), "
    "plot (figure), export (CSV or Parquet tables).",
    no_args_is_help=True,
)

LogArg = Annotated[Path, typer.Argument(help="An MCAP flight log, e.g. logs/flight-….mcap.")]

_METRIC_KEYS = ("steps", "duration_s", "J", "ISE", "E", "control_actions", "overruns")


def metrics_of_log(log: Any, *, name: str = "the log", vehicle: str | None = None) -> Any:
    """RunMetrics recomputed from a FlightLog's steps, with the run metadata it recorded
    (``vehicle``: one vehicle's steps of a several-vehicle log, with its own metadata)."""
    from groundstation.control.model import WeightPreset
    from groundstation.flightlog.limits import bounded_float
    from groundstation.metrics import metrics_from_records

    run = log.run if vehicle is None else {**log.run, **log.metadata.get(f"vehicle.{vehicle}", {})}
    omega = bounded_float(run.get("omega", "nan"), where=f"{name}: metadata run.omega")
    preset = run.get("preset", WeightPreset.AS_FLOWN.value)
    if preset not in {p.value for p in WeightPreset}:
        shown = preset if len(preset) <= 40 else f"{preset[:20]}… ({len(preset)} characters)"
        raise LogFileError(
            f"{name}: the run metadata has preset={shown!r}, which is not one of "
            f"{', '.join(p.value for p in WeightPreset)}: cannot recompute its metrics"
        )
    phases_text = run.get("metric_phases")
    phases = tuple(p for p in phases_text.split(",") if p) if phases_text else ("track",)
    return metrics_from_records(
        log.steps,
        controller=run.get("controller", "unknown"),
        model=run.get("model", "flight"),
        trajectory=run.get("trajectory", run.get("mission", "")),
        omega=omega,
        preset=preset,
        phases=phases,
    )


def recorded_metrics(
    log: Any, *, name: str = "the log", vehicle: str | None = None
) -> dict[str, Any] | None:
    """The metrics JSON the run stored at its end (metadata record ``metrics``), if any.

    Two layouts are read: the whole document under key ``json``
    (``FlightLogWriter.write_metrics``), or one JSON value per top-level key. JSON that
    does not parse, or breaks the limits of ``flightlog/limits.py``, is a ``LogFileError``.
    """
    from groundstation.flightlog.limits import bounded_json

    record_name = "metrics" if vehicle is None else f"metrics.{vehicle}"
    record = log.metadata.get(record_name)
    if not record:
        return None
    where = f"{name}: metadata {record_name}"
    if "json" in record:
        value = bounded_json(record["json"], where=f"{where}.json")
    else:
        value = {k: bounded_json(v, where=f"{where}.{k[:40]}") for k, v in record.items()}
    if not isinstance(value, dict):
        raise LogFileError(f"{where} is JSON, but not an object of metrics")
    return value


def _compare(recomputed: dict[str, Any], recorded: dict[str, Any]) -> list[str]:
    """Keys where the recorded metrics differ from the recomputed ones (rel. 1e-9)."""
    diffs = []
    for key in _METRIC_KEYS:
        a, b = recomputed.get(key), recorded.get(key)
        if a is None or b is None:
            continue
        if isinstance(b, bool) or not isinstance(b, (int, float)):
            diffs.append(f"{key}: log {a!r} vs recorded {str(b)[:40]!r} (not a number)")
        elif not math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12):
            diffs.append(f"{key}: log {a!r} vs recorded {b!r}")
    return diffs


@logs_app.command("info")
@handle_errors
def info(
    log_path: LogArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Duration, topics, message counts, metadata and the metrics recomputed from the log.

    A damaged or cut-off log shows its intact part and exits 1.
    """
    from groundstation.flightlog.reader import read_flight_log

    log = read_flight_log(log_path, allow_damaged=True)
    metrics = metrics_of_log(log, name=str(log_path)).to_json() if log.steps else None
    recorded = recorded_metrics(log, name=str(log_path))
    diffs = _compare(metrics, recorded) if metrics is not None and recorded else []
    out: dict[str, Any] = {
        "file": str(log_path),
        "size_bytes": log_path.stat().st_size,
        "complete": log.complete,
        "damage": log.damage,
        "profile": log.profile,
        "library": log.library,
        "duration_s": log.duration_s,
        "steps": len(log.steps),
        "incomplete_steps": log.incomplete_steps,
        "events": len(log.events),
        "topics": {t.topic: {"schema": t.schema, "messages": t.messages} for t in log.topics},
        "metadata": log.metadata,
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "bytes": len(a.data)}
            for a in log.attachments
        ],
        "metrics": metrics,
        "recorded_metrics_match": None if recorded is None else not diffs,
    }
    per_vehicle = {}
    for v in log.vehicles:  # several vehicles: each one's steps and metrics
        vlog = read_flight_log(log_path, allow_damaged=True, vehicle=v)
        vm = metrics_of_log(vlog, name=str(log_path), vehicle=v).to_json() if vlog.steps else None
        vrec = recorded_metrics(vlog, name=str(log_path), vehicle=v)
        vdiffs = _compare(vm, vrec) if vm is not None and vrec else []
        per_vehicle[v] = (vlog, vm, vrec, vdiffs)
    if per_vehicle:
        out["vehicles"] = {
            v: {
                "steps": len(vlog.steps),
                "duration_s": vlog.duration_s,
                "incomplete_steps": vlog.incomplete_steps,
                "metrics": vm,
                "recorded_metrics_match": None if vrec is None else not vdiffs,
            }
            for v, (vlog, vm, vrec, vdiffs) in per_vehicle.items()
        }
    if as_json:
        typer.echo(json.dumps(out, indent=2, default=_json_default))
    else:
        _print_info(log_path, log, out, metrics, recorded, diffs, per_vehicle)
    _damaged_exit(log_path, log, what="shown")


def _print_info(
    log_path: Path,
    log: Any,
    out: dict[str, Any],
    metrics: dict[str, Any] | None,
    recorded: dict[str, Any] | None,
    diffs: list[str],
    per_vehicle: dict[str, Any],
) -> None:
    typer.echo(f"{log_path}  ({out['size_bytes'] / 1e6:.2f} MB, {log.library})")
    run = log.run
    shown = [run.get(k, "") for k in ("mission", "controller", "command_mode", "uri")]
    if any(shown):
        typer.echo("run: " + " · ".join(v[:80] for v in shown if v))
    if not per_vehicle:
        typer.echo(
            f"duration {log.duration_s:.2f} s, {len(log.steps)} steps, {len(log.events)} events"
            + (f", {log.incomplete_steps} incomplete steps" if log.incomplete_steps else "")
        )
    else:
        typer.echo(f"{len(log.events)} events")
    if per_vehicle:
        typer.echo(f"{len(per_vehicle)} vehicles: {', '.join(per_vehicle)}")
        for v, (vlog, vm, vrec, vdiffs) in per_vehicle.items():
            typer.echo(
                f"vehicle {v}: duration {vlog.duration_s:.2f} s, {len(vlog.steps)} steps"
                + (f", {vlog.incomplete_steps} incomplete steps" if vlog.incomplete_steps else "")
            )
            _print_metrics(vm, vrec, vdiffs)
    else:
        _print_metrics(metrics, recorded, diffs)
    typer.echo("topics:")
    for t in log.topics:
        typer.echo(f"  {t.topic:<16} {t.messages:>8}  {t.schema}")
    for name, record in log.metadata.items():
        typer.echo(f"{name}: " + ", ".join(f"{k}={v}" for k, v in record.items()))
    for a in log.attachments:
        typer.echo(f"attachment: {a.name} ({a.media_type}, {len(a.data)} bytes)")
    for e in log.events[:20]:
        who = "" if e.source == EVENT_SOURCE else f"{e.source}: "
        typer.echo(f"  event t={e.t:8.3f} s [{e.level}] {who}{e.text}")
    if len(log.events) > 20:
        typer.echo(f"  … {len(log.events) - 20} more events")


def _print_metrics(
    metrics: dict[str, Any] | None, recorded: dict[str, Any] | None, diffs: list[str]
) -> None:
    """The readable summary: what the run achieved, before the log's details."""
    if metrics is None:
        typer.echo("metrics: no steps in this log")
        return
    typer.echo(
        f"metrics ({metrics['steps']} steps in phases used for metrics, "
        f"{metrics['duration_s']:.2f} s): J={metrics['J']:.4f} ISE={metrics['ISE']:.4f} "
        f"E={metrics['E']:.4f}"
    )
    for axis, m in metrics["per_axis"].items():
        typer.echo(f"  {axis}: ISE={m['ISE']:.4f} E={m['E']:.4f} J={m['J']:.4f}")
    c = metrics["compute"]
    typer.echo(
        f"compute: total {c['total_s']:.3f} s, mean {c['mean_ms']:.3f} ms, median "
        f"{c['median_ms']:.3f} ms, p99 {c['p99_ms']:.3f} ms, max {c['max_ms']:.3f} ms; "
        f"control actions {metrics['control_actions']}, overruns {metrics['overruns']}, "
        f"infeasible steps {metrics['infeasible_steps']}"
    )
    if recorded is not None:
        if diffs:
            typer.secho(
                "metrics recorded at the end of the run DIFFER: " + "; ".join(diffs),
                fg=typer.colors.RED,
            )
        else:
            typer.echo("metrics recorded at the end of the run: equal to the recomputed ones")


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)


@logs_app.command("verify")
@handle_errors
def verify(log_path: LogArg) -> None:
    """Check structure, CRCs, summary and decoding; exit 1 if damaged, 2 if not an MCAP file."""
    from groundstation.flightlog.integrity import verify_log

    report = verify_log(log_path, name=str(log_path))
    span = (
        (report.end_ns - report.start_ns) / 1e9
        if report.start_ns is not None and report.end_ns is not None
        else 0.0
    )
    typer.echo(
        f"{log_path}: {report.size} bytes, {report.chunks} chunks, {report.messages} messages "
        f"on {report.channels} channels over {span:.2f} s, {report.attachments} attachments, "
        f"{report.metadata} metadata records"
    )
    if report.ok:
        typer.echo("ok: structure, CRCs, summary and message decoding all check out")
        return
    for problem in report.problems:
        typer.secho(f"problem: {problem}", fg=typer.colors.RED, err=True)
    typer.secho(
        f"damaged: {len(report.problems)} problem(s). "
        f"`groundstation logs recover {log_path}` rewrites the intact part into a valid file.",
        fg=typer.colors.RED,
        err=True,
    )
    raise typer.Exit(1)


@logs_app.command("recover")
@handle_errors
def recover(
    log_path: LogArg,
    out: Annotated[
        Path | None,
        typer.Option("-o", "--out", help="Output file (default: LOG with .recovered.mcap)."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite OUT if it exists.")] = False,
) -> None:
    """Rewrite a log cut off by a crash into a valid MCAP (same schemas, channels, metadata)."""
    from groundstation.flightlog.integrity import recover_log, verify_log

    target = out if out is not None else log_path.with_name(log_path.stem + ".recovered.mcap")
    if target.exists() and not force:
        raise LogFileError(f"{target} already exists; pass --force or choose another -o path")
    report = recover_log(log_path, target, name=str(log_path))
    span = (
        (report.end_ns - report.start_ns) / 1e9
        if report.start_ns is not None and report.end_ns is not None
        else 0.0
    )
    if report.was_complete:
        typer.echo(f"{log_path} was already complete; rewritten as is")
    else:
        typer.echo(f"{log_path}: {report.damage}")
    typer.echo(
        f"recovered {report.messages} messages ({span:.2f} s), discarded {report.bytes_discarded} "
        f"bytes at the end → {target}"
    )
    for topic, n in sorted(report.per_topic.items()):
        typer.echo(f"  {topic:<16} {n:>8}")
    check = verify_log(target, name=str(target))
    if not check.ok:
        for problem in check.problems:
            typer.secho(f"problem in the output: {problem}", fg=typer.colors.RED, err=True)
        raise typer.Exit(1)
    typer.echo("output verified: ok")


@logs_app.command("plot")
@handle_errors
def plot(
    log_path: LogArg,
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Figure file: .png or .pdf.", metavar="FIG")
    ],
) -> None:
    """The figure `sim --plot` draws, from a flight log: path, each axis against its reference,
    c, compute time; phase changes and warnings marked.

    A damaged or cut-off log is drawn from its intact part and exits 1.
    """
    from groundstation.commands.log_plot import plot_flight_log
    from groundstation.flightlog.reader import read_flight_log

    if out.suffix.lower() not in (".png", ".pdf"):
        raise UserInputError(f"-o {out}: the figure must end in .png or .pdf, e.g. flight.png")
    if out.is_dir() or not out.parent.is_dir():
        raise UserInputError(
            f"-o {out}: "
            + ("is a directory" if out.is_dir() else f"directory {out.parent} does not exist")
            + "; give a file name in an existing directory"
        )
    log = read_flight_log(log_path, allow_damaged=True)
    plot_flight_log(log, out, name=str(log_path))
    typer.echo(f"figure: {out}")
    _damaged_exit(log_path, log, what="drawn")


@logs_app.command("export")
@handle_errors
def export(
    log_path: LogArg,
    out: Annotated[
        Path,
        typer.Option("-o", "--out", help="Directory for the tables (created).", metavar="DIR"),
    ],
    fmt: Annotated[
        str, typer.Option("--format", help="csv or parquet.", metavar="csv|parquet")
    ] = "csv",
    force: Annotated[
        bool, typer.Option("--force", help="Write into DIR even if it holds files.")
    ] = False,
) -> None:
    """One table per topic (time in seconds, SI columns) and the run metadata, into DIR.

    Columns: docs/contracts.md#exported-tables. A damaged log exports its intact part and
    exits 1.
    """
    import time

    from groundstation.flightlog.export import TableFormat, export_log
    from groundstation.flightlog.reader import read_flight_log

    try:
        table_format = TableFormat(fmt.lower())
    except ValueError:
        raise UserInputError(
            f"--format {fmt!r} is not one of csv, parquet; give --format csv or --format parquet"
        ) from None
    if out.exists() and not out.is_dir():
        raise UserInputError(f"-o {out} is a file; give a directory for the tables")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UserInputError(f"-o {out} is not empty; pass --force or choose another directory")
    t0 = time.perf_counter()
    log = read_flight_log(log_path, allow_damaged=True)
    try:
        result = export_log(log, out, table_format)
    except OSError as exc:
        raise UserInputError(
            f"cannot write to {out}: {exc.strerror}; choose a writable directory"
        ) from exc
    dt = time.perf_counter() - t0
    for path, rows in result.tables.values():
        typer.echo(f"  {path.name:<22} {rows:>8} rows  {path.stat().st_size / 1e3:>9.1f} kB")
    for path in result.side_files:
        typer.echo(f"  {path.name:<22} {'':>13} {path.stat().st_size / 1e3:>9.1f} kB")
    typer.echo(
        f"exported {len(result.tables)} tables ({table_format.value}) to {out}: "
        f"{result.bytes / 1e6:.2f} MB in {dt:.2f} s"
    )
    _damaged_exit(log_path, log, what="exported")


def _damaged_exit(log_path: Path, log: Any, *, what: str) -> None:
    if not log.complete:
        typer.secho(
            f"{log_path} is damaged or cut off ({log.damage}); {what}: its intact part. "
            f"Repair it with `groundstation logs recover {log_path}`.",
            fg=typer.colors.YELLOW,
            err=True,
        )
        raise typer.Exit(1)
