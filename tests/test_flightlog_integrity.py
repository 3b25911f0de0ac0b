"""verify finds every kind of damage; recover turns any cut-off prefix into a valid log."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.flightlog import FlightLogWriter
from groundstation.flightlog.integrity import recover_log, verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.flightlog.scan import scan_mcap
from groundstation.flightlog.synthetic import synthetic_flight, write_synthetic_log
from groundstation.metrics import metrics_from_records

runner = CliRunner()


@pytest.fixture(scope="module")
def flight():
    return synthetic_flight(6.0, seed=5)


@pytest.fixture(scope="module")
def flushed(flight):
    """A log written with a simulated clock, and (steps written, bytes on the stream) per flush."""
    steps, events = flight
    now = [0.0]
    buf = io.BytesIO()
    marks = []  # (steps written, stream size) whenever the stream grew
    with FlightLogWriter.open(
        buf, metadata={"mission": "m"}, flush_interval_s=0.5, clock=lambda: now[0]
    ) as log:
        for t, level, text in events[:1]:
            log.event(t, level, text)
        for s in steps:
            now[0] = s.t
            before = len(buf.getvalue())
            log.write_step(s)
            if len(buf.getvalue()) > before:
                marks.append((log.steps_written, len(buf.getvalue())))
    return buf.getvalue(), marks


def test_a_complete_log_verifies(flushed):
    data, _ = flushed
    report = verify_log(data)
    assert report.ok, report.problems
    assert report.complete and report.chunks > 10
    assert report.per_topic["/timing"] == 600


@pytest.mark.parametrize("fraction", [0.13, 0.31, 0.5, 0.77, 0.93, 0.999])
def test_recover_of_any_prefix_gives_a_valid_log_holding_the_flushed_steps(
    flight, flushed, fraction
):
    """Cut at byte n: every step flushed before n comes back, in order, exactly; no more."""
    steps, _ = flight
    data, marks = flushed
    n = int(len(data) * fraction)
    cut = data[:n]
    assert not verify_log(cut).ok
    out = io.BytesIO()
    report = recover_log(cut, out)
    assert not report.was_complete and report.damage
    fixed = out.getvalue()
    check = verify_log(fixed)
    assert check.ok, check.problems
    got = read_flight_log(fixed)
    flushed_before = max((k for k, size in marks if size <= n), default=0)
    flushed_after = min((k for k, size in marks if size > n), default=len(steps))
    assert flushed_before <= len(got.steps) <= flushed_after
    for a, b in zip(got.steps, steps, strict=False):
        assert a.t == b.t
        np.testing.assert_array_equal(a.position, b.position)
        assert a.axes[2].output == b.axes[2].output
    assert got.incomplete_steps == 0
    assert got.metadata["recovery"]["source_complete"] == "false"
    assert got.run == {"mission": "m"}


def test_recover_keeps_schemas_channels_metadata_and_attachments(flight):
    steps, events = flight
    buf = io.BytesIO()
    write_synthetic_log(buf, steps, events, flush_interval_s=0.25)
    data = buf.getvalue()
    cut = data[: int(len(data) * 0.6)]
    out = io.BytesIO()
    recover_log(cut, out)
    a, b = scan_mcap(data), scan_mcap(out.getvalue())
    assert {(s.name, s.encoding, s.data) for s in a.schemas.values()} == {
        (s.name, s.encoding, s.data) for s in b.schemas.values()
    }
    assert {(c.topic, c.message_encoding) for c in a.channels.values()} == {
        (c.topic, c.message_encoding) for c in b.channels.values()
    }
    assert [(m.name, m.metadata) for m in a.metadata] == [
        (m.name, m.metadata) for m in b.metadata if m.name != "recovery"
    ]
    assert [(x.name, x.media_type, x.data) for x in a.attachments] == [
        (x.name, x.media_type, x.data) for x in b.attachments
    ]
    assert b.header.profile == a.header.profile


def test_recovering_a_complete_log_changes_no_message(flushed):
    data, _ = flushed
    out = io.BytesIO()
    report = recover_log(data, out)
    assert report.was_complete and report.bytes_discarded == 0
    a, b = scan_mcap(data), scan_mcap(out.getvalue())
    assert [(m.log_time, m.sequence, m.data) for m in a.messages] == [
        (m.log_time, m.sequence, m.data) for m in b.messages
    ]


def test_a_flipped_byte_in_a_chunk_is_found_and_the_other_chunks_survive(flushed):
    data, _ = flushed
    scan = scan_mcap(data)
    bad = bytearray(data)
    bad[len(data) // 2] ^= 0x5A
    report = verify_log(bytes(bad))
    assert not report.ok
    assert any("crc" in p.lower() or "damaged" in p for p in report.problems)
    out = io.BytesIO()
    recover_log(bytes(bad), out)
    fixed = scan_mcap(out.getvalue())
    assert fixed.complete
    lost = len(scan.messages) - len(fixed.messages)
    assert 0 < lost < len(scan.messages) // 5  # one chunk of ~0.5 s out of 6 s


def test_a_tampered_summary_is_found(flushed):
    data, _ = flushed
    scan = scan_mcap(data)
    bad = bytearray(data)
    bad[scan.footer.summary_start + 20] ^= 0x01  # inside the first summary record
    report = verify_log(bytes(bad))
    assert not report.ok


def test_messages_that_do_not_decode_are_reported(flight):
    steps, _ = flight
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    from groundstation.flightlog.proto import flightlog_pb2 as pb

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    sid = w.register_schema(
        "groundstation.flightlog.Timing",
        "protobuf",
        build_file_descriptor_set(pb.Timing).SerializeToString(),
    )
    cid = w.register_channel("/timing", "protobuf", sid)
    w.add_message(cid, 1, b"\xff\xff\xff", 1)
    w.finish()
    report = verify_log(buf.getvalue())
    assert any("/timing: 1 messages do not decode" in p for p in report.problems)


# -- the CLI --------------------------------------------------------------------


@pytest.fixture()
def log_file(tmp_path, flight):
    steps, events = flight
    path = tmp_path / "flight.mcap"
    write_synthetic_log(path, steps, events)
    return path


def test_cli_verify_exit_codes(tmp_path, log_file):
    ok = runner.invoke(app, ["logs", "verify", str(log_file)])
    assert ok.exit_code == 0 and "ok" in ok.output
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_file.read_bytes()[:-5000])
    damaged = runner.invoke(app, ["logs", "verify", str(cut)])
    assert damaged.exit_code == 1
    assert "logs recover" in damaged.output
    text = tmp_path / "notes.txt"
    text.write_text("not a log")
    assert runner.invoke(app, ["logs", "verify", str(text)]).exit_code == 2
    missing = runner.invoke(app, ["logs", "verify", str(tmp_path / "nope.mcap")])
    assert missing.exit_code == 2 and "does not exist" in missing.output
    assert "Traceback" not in missing.output


def test_cli_recover_writes_a_file_that_verifies(tmp_path, log_file):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_file.read_bytes()[: log_file.stat().st_size // 2])
    result = runner.invoke(app, ["logs", "recover", str(cut)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "cut.recovered.mcap"
    assert "output verified: ok" in result.output
    assert verify_log(out).ok
    again = runner.invoke(app, ["logs", "recover", str(cut)])
    assert again.exit_code == 2 and "--force" in again.output
    same = runner.invoke(app, ["logs", "recover", str(cut), "-o", str(cut), "--force"])
    assert same.exit_code == 2


def test_cli_info_recomputes_the_metrics(flight, log_file):
    steps, _ = flight
    result = runner.invoke(app, ["logs", "info", str(log_file), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    expected = metrics_from_records(
        steps, controller="eic", model="synthetic", trajectory="lab", omega=0.6
    ).to_json()
    assert info["metrics"] == json.loads(json.dumps(expected))
    assert info["steps"] == len(steps) and info["complete"] is True
    assert info["topics"]["/cf/pose"]["messages"] == len(steps)
    assert info["attachments"][0]["name"] == "synthetic-lab.toml"
    human = runner.invoke(app, ["logs", "info", str(log_file)])
    assert human.exit_code == 0 and "ISE=" in human.output and "/control" in human.output
