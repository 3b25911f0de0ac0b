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

    rows = [r for r in table.to_pylist() if r["status"] == "ok"]
    paths = []
    for factor in _varied(rows):
        sub = _nominal(rows, _varied(rows), factor)
        levels = sorted({_level(r, factor) for r in sub})
        for metric in METRICS:
            if all(math.isnan(_value(r, metric)) for r in sub):
                continue  # ISE_true: only the simulations know the true state
            fig, ax = plt.subplots(figsize=(5.0, 3.4), dpi=120)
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
                line = ax.plot(x, med, marker="o", ls=ls, label=label)[0]
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
            ax.set_xlabel(factor)
            ax.set_ylabel(metric)
            vals = [_value(r, metric) for r in sub if not math.isnan(_value(r, metric))]
            if metric in ("ISE", "E", "J") and min(vals) > 0 and max(vals) > 10 * min(vals):
                ax.set_yscale("log")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
            ax.set_title(f"{metric} vs {factor} (median, min–max over seeds)", fontsize=9)
            fig.tight_layout()
            path = out / f"fig_{metric}_vs_{factor}.png"
            fig.savefig(path)
            plt.close(fig)
            paths.append(path)
    return paths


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
        sub = _nominal(ok, varied, factor)
        levels = sorted({_level(r, factor) for r in sub})
        lines += [
            f"## ISE vs {factor}",
            "",
            "Median over seeds (other factors nominal); in brackets the ratio to the same "
            "controller's nominal ISE (first level, no compensation); `vN` = N runs with a "
            "constraint violation; failed runs are listed below and left out.",
            "",
            "| controller | comp. | " + " | ".join(f"{lv:g}" for lv in levels) + " |",
            "|---|---|" + "---|" * len(levels),
        ]
        for ctrl, comp in _groups(sub):
            base = _median(
                [
                    r["ISE"]
                    for r in sub
                    if r["controller"] == ctrl
                    and _comp(r) == "no"
                    and _level(r, factor) == levels[0]
                ]
            )
            cells = []
            for lv in levels:
                sel = [
                    r
                    for r in sub
                    if r["controller"] == ctrl and _comp(r) == comp and _level(r, factor) == lv
                ]
                med = _median([r["ISE"] for r in sel])
                nv = sum(1 for r in sel if r["violations"] > 0)
                ratio = f" ({med / base:.2f}×)" if base == base and base > 0 else ""
                cells.append(f"{_fmt(med)}{ratio}" + (f" v{nv}" if nv else ""))
            lines.append(f"| {ctrl} | {comp} | " + " | ".join(cells) + " |")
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
