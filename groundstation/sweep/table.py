"""The sweep's table: one Parquet file, a row per run, sorted by run id."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from groundstation.sweep.executors import RUNS_DIR, row_path
from groundstation.sweep.runs import Run

TABLE = "results.parquet"


def combine(out: Path, runs: list[Run]) -> pa.Table:
    """The rows of ``runs`` found in ``out`` (sorted by run id), written to ``results.parquet``
    (written to a temporary name, then renamed)."""
    rows = [
        json.loads(row_path(out, r).read_text(encoding="utf-8"))
        for r in sorted(runs, key=lambda r: r.run_id)
        if row_path(out, r).is_file()
    ]
    # rows written before a column existed get it as null (pyarrow takes the first row's keys)
    keys = list(dict.fromkeys(k for row in rows for k in row))
    table = pa.Table.from_pylist([{k: row.get(k) for k in keys} for row in rows])
    tmp = out / f".{TABLE}.tmp"
    pq.write_table(table, tmp)
    tmp.replace(out / TABLE)
    return table


def result_ids(out: Path) -> set[str]:
    """Run ids with a saved row in ``out``."""
    return {p.stem for p in (out / RUNS_DIR).glob("*.json")}
