"""Other tools decode our logs without our code: Rerun's own MCAP reader (protobuf + Foxglove)."""

from __future__ import annotations

from collections import Counter

import pytest

from groundstation.flightlog.synthetic import synthetic_flight, write_synthetic_log


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    steps, events = synthetic_flight(3.0, seed=8)
    path = tmp_path_factory.mktemp("interop") / "flight.mcap"
    write_synthetic_log(path, steps, events)
    return path, steps, events


def _rows_and_columns(reader):
    rows: Counter[str] = Counter()
    columns: dict[str, set[str]] = {}
    for chunk in reader.stream().to_chunks():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] += chunk.num_rows
        columns.setdefault(chunk.entity_path, set()).update(chunk.to_record_batch().schema.names)
    return rows, columns


def test_rerun_decodes_every_topic_with_foxglove_semantics(log_path):
    from rerun.chunk import McapReader

    path, steps, events = log_path
    rows, columns = _rows_and_columns(McapReader(path))
    k = len(steps)
    for topic in ("/cf/pose", "/tf", "/cf/velocity", "/reference", "/control", "/timing"):
        assert rows[topic] == k, topic
    assert rows["/command"] == sum(s.command is not None for s in steps)
    assert rows["/events"] == len(events)
    # Foxglove schemas become Rerun archetypes; ours become decoded protobuf structs.
    assert "Transform3D:translation" in columns["/tf"]
    assert "InstancePoses3D:translations" in columns["/cf/pose"]
    assert "TextLog:text" in columns["/events"]
    assert "groundstation.flightlog.Timing:message" in columns["/timing"]


def test_rerun_recover_mode_and_our_recovery_keep_the_same_steps_of_a_cut_off_log(
    log_path, tmp_path
):
    from rerun.chunk import McapReader

    from groundstation.flightlog.integrity import recover_log

    path, steps, _ = log_path
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rows, _ = _rows_and_columns(McapReader(cut, recover=True))
    assert 0 < rows["/timing"] < len(steps)
    fixed = tmp_path / "fixed.mcap"
    recover_log(cut, fixed)
    rows_fixed, _ = _rows_and_columns(McapReader(fixed))
    assert rows_fixed["/timing"] == rows["/timing"]
