"""The sweep's report: Markdown tables and one figure per (metric, factor).

Each figure: the metric against one factor's levels, a line per (controller, compensation),
the median over seeds and the other factors' levels held at their nominal (first) level,
the band from the minimum to the maximum over seeds.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pyarrow as pa

FACTOR_COLUMNS = (
    "latency_ms",
    "loss",
    "mass_scale",
    "thrust_scale",
    "motor_tau_s",
    "lighthouse_bias_m",
    "wind_gust_mps",
    "battery_r_ohm",
    "noise",
)
METRICS = ("ISE", "ISE_true", "E", "J", "violations", "infeasible_steps")
NOMINAL = {
    "latency_ms": 0.0,
    "loss": 0.0,
    "mass_scale": 1.0,
    "thrust_scale": 1.0,
    "lighthouse_bias_m": 0.0,
    "wind_gust_mps": 0.0,
    "battery_r_ohm": 0.12,
    "noise": False,
}
COMPENSATION = {"no": "", "yes": " + comp.", "auto": " + comp. auto"}
"""Compensation labels (table column, figure legend suffix)."""


def _level(row: dict[str, Any], factor: str) -> Any:
    """The row's level of ``factor``; a row from before the factor existed has its nominal."""
    v = row.get(factor)
    return NOMINAL.get(factor) if v is None else v


def _value(row: dict[str, Any], metric: str) -> float:
    v = row.get(metric)
    return math.nan if v is None else float(v)


def _comp(row: dict[str, Any]) -> str:
    if not row["compensation"]:
        return "no"
    return "auto" if row.get("latency_auto") else "yes"


def _varied(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for f in FACTOR_COLUMNS:
        levels = {_level(r, f) for r in rows if _level(r, f) is not None}
        if len(levels) > 1:
            out.append(f)
    return out


def _nominal(rows: list[dict[str, Any]], varied: list[str], keep: str) -> list[dict[str, Any]]:
    """Rows whose other varied factors are at their nominal level (the smallest when the
    nominal is not among the levels)."""
    base = {}
    for f in varied:
        if f == keep:
            continue
        levels = sorted({_level(r, f) for r in rows})
        base[f] = NOMINAL[f] if NOMINAL.get(f) in levels else levels[0]
    return [r for r in rows if all(_level(r, f) == v for f, v in base.items())]


def _median(v: list[float]) -> float:
    s = sorted(v)
    n = len(s)
    return math.nan if n == 0 else (s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2]))


def _groups(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    order = list(COMPENSATION)
    return sorted(
        {(r["controller"], _comp(r)) for r in rows}, key=lambda g: (g[0], order.index(g[1]))
    )


def figures(table: pa.Table, out: Path) -> list[Path]:
    """Write ``fig_<metric>_vs_<factor>.png`` for every metric and varied factor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    everything = table.to_pylist()
    rows = [r for r in everything if r["status"] == "ok"]
    controllers = sorted({r["controller"] for r in everything})
    colour = {c: f"C{i}" for i, c in enumerate(controllers)}  # one colour per controller
    paths = []
    for factor in _varied(rows):
        sub = _nominal(rows, _varied(rows), factor)
        lost = [r for r in _nominal(everything, _varied(rows), factor) if r["status"] != "ok"]
        levels = sorted({_level(r, factor) for r in sub})
        for metric in METRICS:
            if all(math.isnan(_value(r, metric)) for r in sub):
                continue  # ISE_true: only the simulations know the true state
            fig, ax = plt.subplots(figsize=(5.6, 3.6), dpi=120)
            for ctrl, comp in _groups(sub):
                med, lo, hi = [], [], []
                for lv in levels:
                    v = [
                        _value(r, metric)
                        for r in sub
                        if _level(r, factor) == lv and r["controller"] == ctrl and _comp(r) == comp
                    ]
                    med.append(_median(v))
                    lo.append(min(v) if v else math.nan)
                    hi.append(max(v) if v else math.nan)
                x = [float(lv) for lv in levels]
                label = f"{ctrl}{COMPENSATION[comp]}"
                ls = {"no": "-", "yes": "--", "auto": ":"}[comp]
                c = colour[ctrl]
                ax.plot(x, med, marker="o", ms=4, ls=ls, color=c, label=label)
                ax.fill_between(x, lo, hi, color=c, alpha=0.15, lw=0)
                # a level where every run of this line ended in a failsafe: × at the top
                failed = sorted(
                    {
                        float(_level(r, factor))
                        for r in lost
                        if r["controller"] == ctrl and _comp(r) == comp
                    }
                )
                if failed:
                    ax.plot(
                        failed,
                        [0.97] * len(failed),
                        marker="x",
                        ls="none",
                        color=c,
                        transform=ax.get_xaxis_transform(),
                        clip_on=False,
                    )
            ax.set_xlabel(factor)
            ax.set_ylabel(metric)
            vals = [_value(r, metric) for r in sub if not math.isnan(_value(r, metric))]
            if metric in ("ISE", "E", "J") and min(vals) > 0 and max(vals) > 10 * min(vals):
                ax.set_yscale("log")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6, ncol=2)
            title = f"{metric} vs {factor} (median, min–max over seeds"
            title += "; ×: runs ended by a failsafe)" if lost else ")"
            ax.set_title(title, fontsize=8)
            fig.tight_layout()
            path = out / f"fig_{metric}_vs_{factor}.png"
            fig.savefig(path)
            plt.close(fig)
            paths.append(path)
    return paths


def _base(rows: list[dict[str, Any]], factor: str) -> Any:
    """The level a table holds ``factor`` at: its nominal, else its smallest."""
    levels = sorted({_level(r, factor) for r in rows if _level(r, factor) is not None})
    return NOMINAL[factor] if NOMINAL.get(factor) in levels else (levels[0] if levels else None)


def _table(
    rows: list[dict[str, Any]],
    factor: str,
    groups: list[tuple[str, str, Any]],
    *,
    label: str | None = None,
) -> list[str]:
    """Markdown rows: per (controller, compensation[, level of ``label``]) the median ISE
    of the finished runs at each level of ``factor``, its ratio to the controller's nominal
    ISE, and the counts of runs with violations (vN) and failsafes (fN)."""
    levels = sorted({_level(r, factor) for r in rows})
    extra = f" {label} |" if label else ""
    out = [
        "| controller | comp. |" + extra + " " + " | ".join(f"{lv:g}" for lv in levels) + " |",
        "|---|---|" + ("---|" if label else "") + "---|" * len(levels),
    ]
    varied = [f for f in FACTOR_COLUMNS if len({_level(r, f) for r in rows}) > 1]
    for ctrl, comp, lv_other in groups:
        nominal = [
            r["ISE"]
            for r in rows
            if r["controller"] == ctrl
            and _comp(r) == "no"
            and r["status"] == "ok"
            and all(_level(r, f) == _base(rows, f) for f in varied)
        ]
        base = _median(nominal)
        cells = []
        for lv in levels:
            sel = [
                r
                for r in rows
                if r["controller"] == ctrl
                and _comp(r) == comp
                and _level(r, factor) == lv
                and (label is None or _level(r, label) == lv_other)
            ]
            done = [r for r in sel if r["status"] == "ok"]
            med = _median([r["ISE"] for r in done])
            nv = sum(1 for r in done if r["violations"] > 0)
            nf = len(sel) - len(done)
            ratio = f" ({med / base:.2f}×)" if med == med and base == base and base > 0 else ""
            cells.append(
                f"{_fmt(med)}{ratio}" + (f" v{nv}" if nv else "") + (f" f{nf}" if nf else "")
            )
        other = f" {lv_other:g} |" if label else ""
        out.append(f"| {ctrl} | {comp} |{other} " + " | ".join(cells) + " |")
    return out


def _fmt(v: float) -> str:
    return "—" if v != v else f"{v:.4g}"


def markdown(table: pa.Table, *, title: str, command: str, figs: list[Path]) -> str:
    """The report: what ran, a table per varied factor (median ISE / violations per
    controller and compensation), the ratio to the nominal ISE, failures, provenance."""
    rows = table.to_pylist()
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] != "ok"]
    lines = [f"# Sweep `{title}`", "", f"Command: `{command}`", ""]
    lines.append(
        f"{len(rows)} runs ({len(ok)} ok, {len(failed)} failed); plant "
        f"{', '.join(sorted({r['plant'] for r in rows}))}; seeds "
        f"{len({r['seed'] for r in rows})}; duration {rows[0]['duration_s']:g} s."
        if rows
        else "No runs."
    )
    lines.append("")
    varied = _varied(ok)
    for factor in varied:
        sub = _nominal(rows, varied, factor)
        lines += [
            f"## ISE vs {factor}",
            "",
            "Median over seeds of the runs that finished (other factors nominal); in brackets "
            "the ratio to the same controller's nominal ISE (first level, no compensation); "
            "`vN` = N runs with a constraint violation, `fN` = N runs ended by a failsafe "
            "(listed below; left out of the median).",
            "",
        ]
        lines += _table(sub, factor, [(ctrl, comp, None) for ctrl, comp in _groups(sub)])
        lines.append("")
    if "latency_ms" in varied:
        for other in (f for f in varied if f != "latency_ms"):
            sub = [
                r
                for r in rows
                if all(
                    _level(r, f) == _base(rows, f) for f in varied if f not in (other, "latency_ms")
                )
            ]
            groups = sorted(
                {(r["controller"], _comp(r), _level(r, other)) for r in sub},
                key=lambda g: (g[0], list(COMPENSATION).index(g[1]), g[2]),
            )
            lines += [
                f"## ISE vs latency_ms and {other}",
                "",
                f"As above, one row per level of {other}; the ratio is to the controller's "
                "nominal ISE (every factor at its first level, no compensation).",
                "",
            ]
            lines += _table(sub, "latency_ms", groups, label=other)
            lines.append("")
    if failed:
        lines += [
            "## Failed runs",
            "",
            "| run | controller | factors | error |",
            "|---|---|---|---|",
        ]
        for r in failed[:50]:
            fac = ", ".join(f"{f}={_level(r, f)}" for f in varied)
            lines.append(f"| {r['run_id']} | {r['controller']} | {fac} | {r['error'][:120]} |")
        lines.append("")
    if ok:
        walls = [r["wall_s"] for r in ok]
        lines += [
            "## Compute",
            "",
            f"Wall time per run: median {_median(walls):.3g} s, max {max(walls):.3g} s; "
            f"controller step: median of the per-run means "
            f"{_median([r['compute_mean_s'] for r in ok]) * 1e3:.3g} ms, largest step "
            f"{max(r['compute_max_s'] for r in ok) * 1e3:.3g} ms.",
            "",
        ]
    if rows:
        prov = {k: v for k, v in rows[0].items() if k.startswith("version_")}
        lines += [
            "## Provenance",
            "",
            ", ".join(f"{k.removeprefix('version_')} {v}" for k, v in prov.items()),
            "",
        ]
    if figs:
        lines += ["## Figures", ""]
        lines += [f"![{p.stem}]({p.name})" for p in figs]
        lines.append("")
    return "\n".join(lines)
