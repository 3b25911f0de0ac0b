"""Mission files: every shipped mission validates; every malformed one names its field."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.design_estimate import (
    BASE_MEMORY_BYTES,
    MEMORY_LIMIT_BYTES,
    TIME_LIMIT_S,
    largest_mpc_horizon,
)
from groundstation.core.command import CommandMode, ThrustMap
from groundstation.core.errors import MissionError
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.mission import (
    DEFAULT_URI,
    MAX_FILE_BYTES,
    MissionFile,
    load_mission,
    parse_mission,
)
from groundstation.mission.values import vehicle_z_bounds

MISSIONS = sorted(Path(__file__).resolve().parent.parent.glob("missions/*.toml"))
MAIN = Path(__file__).resolve().parent.parent / "missions" / "lab_lemniscate_eic.toml"

MINIMAL = """
format_version = 1
name = "t"
[trajectory]
kind = "hover"
duration_s = 2.0
position = [0.0, 0.0, 0.8]
[controller]
kind = "eic"
[geofence]
min = [-1.0, -1.0, -0.2]
max = [1.0, 1.0, 1.5]
"""


def test_shipped_missions_exist():
    names = {p.stem for p in MISSIONS}
    for required in (
        "hover",
        "ellipse",
        "lab_lemniscate_eic",
        "lab_lemniscate_eic_zdistance",
        "lab_lemniscate_ic",
        "lab_lemniscate_mpcmb",
    ):
        assert required in names


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_shipped_missions_validate(path):
    m = load_mission(path)
    assert m.name == path.stem
    assert m.uri == DEFAULT_URI
    pos, _ = m.trajectory.sample(m.trajectory.times())
    assert np.all(pos >= m.geofence.lo) and np.all(pos <= m.geofence.hi)


def test_main_mission_is_the_lab_lemniscate():
    m = load_mission(MAIN)
    assert m.controller.kind is ControllerKind.EIC
    assert m.command_mode is CommandMode.THRUST
    assert m.trajectory.duration_s == 30.0
    t = np.linspace(0.0, 30.0, 301)
    pos, vel = m.trajectory.sample(t)
    # docs/control.md#reference-trajectories:
    # x = 1.5 cos 0.6t, y = 0.75 sin 1.2t, z = 0.7 - 0.56 cos 0.9t
    np.testing.assert_allclose(pos[:, 0], 1.5 * np.cos(0.6 * t), atol=1e-12)
    np.testing.assert_allclose(pos[:, 1], 0.75 * np.sin(1.2 * t), atol=1e-12)
    np.testing.assert_allclose(pos[:, 2], 0.7 - 0.56 * np.cos(0.9 * t), atol=1e-12)
    assert np.all(vel == 0.0)  # the paper's zero velocity references


def test_zdistance_variant_differs_only_in_mode():
    a = load_mission(MAIN)
    b = load_mission(MAIN.with_name("lab_lemniscate_eic_zdistance.toml"))
    assert b.command_mode is CommandMode.ZDISTANCE
    # the z input box is the vehicle's in thrust mode only (the firmware holds z otherwise)
    assert b.controller.options.z_input_bounds is None
    assert replace(a.controller, options=replace(a.controller.options, z_input_bounds=None)) == (
        b.controller
    )
    assert a.takeoff.height_m == b.takeoff.height_m
    np.testing.assert_array_equal(a.takeoff.start, b.takeoff.start)
    np.testing.assert_array_equal(a.geofence.lo, b.geofence.lo)


def test_defaults_of_a_minimal_mission():
    m = parse_mission(MINIMAL)
    assert m.uri == "mock://0"
    assert m.command_mode is CommandMode.THRUST
    assert m.limits.max_tilt_rad == pytest.approx(math.radians(30.0))
    np.testing.assert_allclose(m.takeoff.start, [0.0, 0.0, 0.8])


def _mutate(old: str, new: str) -> str:
    assert old in MINIMAL
    return MINIMAL.replace(old, new)


@pytest.mark.parametrize(
    "text, field, hint",
    [
        (_mutate('kind = "eic"', 'kind = "pid"'), "controller.kind", "'eic'"),
        (_mutate("format_version = 1", "format_version = 2"), "format_version", "1"),
        (_mutate('name = "t"', 'name = "t"\ncolour = "red"'), "colour", "allowed"),
        (_mutate("duration_s = 2.0", "duration_s = -1"), "trajectory.duration_s", "≥ 0.1"),
        (_mutate("duration_s = 2.0", "duration_s = true"), "trajectory.duration_s", "number"),
        (_mutate("duration_s = 2.0", 'duration_s = "2"'), "trajectory.duration_s", "[0.1, 3600]"),
        (
            _mutate("[geofence]", "[takeoff]\nclimb_speed = 0.05\n[geofence]"),
            "takeoff.climb_speed",
            "must be > 0.05; allowed: (0.05, 1.5]",
        ),
        (
            _mutate("duration_s = 2.0", ""),
            "trajectory.duration_s",
            "missing; add it, a number in [0.1",
        ),
        (_mutate("duration_s = 2.0", "duration_s = inf"), "trajectory.duration_s", "finite"),
        (_mutate("duration_s = 2.0", 'duration_s = "long"'), "trajectory.duration_s", "number"),
        (
            _mutate("position = [0.0, 0.0, 0.8]", "position = [0.0, 0.8]"),
            "trajectory.position",
            "[x, y, z]",
        ),
        (_mutate("[geofence]", "[geofence]\nradius = 3"), "geofence.radius", "allowed"),
        (_mutate("position = [0.0, 0.0, 0.8]", "omega = 0.6"), "trajectory.omega", "position"),
        (_mutate('kind = "hover"', 'kind = "spiral"'), "trajectory.kind", "'lemniscate'"),
        (_mutate('kind = "hover"\n', ""), "trajectory.kind", "missing"),
        (_mutate('name = "t"', 'name = "a b/c"'), "name", "letters, digits"),
        (_mutate('name = "t"', 'name = "t"\nuri = "radio:/0/80"'), "uri", "radio://"),
        (
            _mutate('kind = "eic"', 'kind = "eic"\n[controller.options]\nmpcmb_tied = 1'),
            "controller.options.mpcmb_tied",
            "true or false",
        ),
        (
            _mutate('kind = "eic"', 'kind = "eic"\n[controller.options]\nhorizon = 800.0'),
            "controller.options.horizon",
            "integer",
        ),
        (
            _mutate('kind = "eic"', 'kind = "eic"\n[controller.options]\nmpcmb_coarse_ts = 0.015'),
            "controller.options.mpcmb_coarse_ts",
            "whole multiple",
        ),
        (
            _mutate("[geofence]", "[limits]\nmax_thrust_n = 0.2\nmass_kg = 0.05\n[geofence]"),
            "limits.max_thrust_n",
            "weight",
        ),
        (
            _mutate("[geofence]", '[vehicle]\nthrust_map = "pwm"\n[geofence]'),
            "vehicle.thrust_map",
            "'compensated-upgrade'",
        ),
        (
            _mutate("[geofence]", '[vehicle]\ncalibrate_thrust = "yes"\n[geofence]'),
            "vehicle.calibrate_thrust",
            "true or false",
        ),
        (_mutate("[geofence]", "[geofence]\n[limits]"), "geofence.min", "missing"),
        (
            _mutate("[geofence]", "[takeoff]\nstart = [0, 0]\n[geofence]"),
            "takeoff.start",
            "list of 3 entries",
        ),
        (
            _mutate("[geofence]", '[takeoff]\nstart = "x"\n[geofence]'),
            "takeoff.start",
            "list of 3 entries",
        ),
        (_mutate("[trajectory]", "trajectory = 3\n[other]"), "trajectory", "table"),
        (_mutate("min = [-1.0, -1.0, -0.2]", "min = [1.0, -1.0, -0.2]"), "geofence", "min < max"),
        (
            _mutate('kind = "eic"', 'kind = "eic"\n[failsafe]\nstale_pose_s = 0'),
            "failsafe.stale_pose_s",
            "≥",
        ),
        (
            _mutate('kind = "eic"', 'kind = "eic"\ncommand_mode = "velocity"'),
            "controller.command_mode",
            "allowed",
        ),
        (MINIMAL + '\ncommand_mode = "velocity"\n', "geofence.command_mode", "allowed"),
        (
            _mutate('name = "t"', 'name = "t"\ncommand_mode = "velocity"'),
            "command_mode",
            "'zdistance'",
        ),
        ("format_version = 1\nname = [", "not valid TOML", "TOML"),
        (
            _mutate('kind = "eic"', 'kind = "mpc"\n[controller.options]\nqp_budget_s = 0'),
            "controller.options.qp_budget_s",
            "> 0",
        ),
    ],
)
def test_malformed_mission_names_the_field(text, field, hint):
    with pytest.raises(MissionError) as err:
        parse_mission(text)
    msg = str(err.value)
    assert field in msg and hint in msg


def test_trajectory_leaving_the_geofence_is_refused():
    text = _mutate("position = [0.0, 0.0, 0.8]", "position = [0.0, 0.0, 1.48]")
    with pytest.raises(MissionError, match="outside the geofence"):
        parse_mission(text)


def test_harmonic_trajectory_leaving_the_geofence_names_the_time():
    text = MINIMAL.replace(
        """kind = "hover"
duration_s = 2.0
position = [0.0, 0.0, 0.8]""",
        """kind = "sinusoid"
duration_s = 10.0
centre = [0.0, 0.0, 0.8]
amplitude = [1.2, 0.0, 0.0]
angular_rate = [0.5, 0.0, 0.0]""",
    )
    with pytest.raises(MissionError) as err:
        parse_mission(text)
    msg = str(err.value)
    # x = 1.2 sin 0.5t first exceeds 1.0 - 0.05 m at t = asin(0.95/1.2)/0.5 ≈ 1.83 s
    t_first = math.asin(0.95 / 1.2) / 0.5
    assert f"t = {math.ceil(t_first * 100) / 100:.2f} s" in msg
    assert "x = " in msg


def test_missing_file_is_a_mission_error(tmp_path):
    with pytest.raises(MissionError, match="not found"):
        load_mission(tmp_path / "nope.toml")


def test_hover_mission_documents_the_true_defaults():
    """missions/hover.toml spells out every optional key: its values must be the defaults."""
    documented = load_mission(MAIN.with_name("hover.toml"))
    minimal = parse_mission(
        MINIMAL.replace("duration_s = 2.0", "duration_s = 10.0").replace(
            "[geofence]", "[takeoff]\nheight_m = 0.8\n[geofence]"
        )
    )
    assert documented.failsafe == minimal.failsafe
    assert documented.landing == minimal.landing
    assert documented.limits == minimal.limits
    assert documented.controller == minimal.controller
    assert documented.command_mode is minimal.command_mode
    assert documented.uri == minimal.uri
    t_doc, t_min = documented.takeoff, minimal.takeoff
    assert (t_doc.climb_speed, t_doc.transit_speed, t_doc.hold_s) == (
        t_min.climb_speed,
        t_min.transit_speed,
        t_min.hold_s,
    )
    np.testing.assert_array_equal(t_doc.start, t_min.start)


# --- misspellings, several problems at once -------------------------------------------------


def test_misspelled_required_key_is_unknown_and_named_as_the_likely_misspelling():
    with pytest.raises(MissionError) as err:
        parse_mission(_mutate("duration_s = 2.0", "duraton_s = 2.0"))
    msg = str(err.value)
    assert "'trajectory.duraton_s': unknown key; did you mean 'duration_s'?" in msg
    assert "'trajectory.duration_s': missing" in msg
    assert "'trajectory.duraton_s' looks like a misspelling" in msg


def test_misspelled_table_is_named_for_the_missing_table():
    with pytest.raises(MissionError) as err:
        parse_mission(_mutate("[geofence]", "[geofense]"))
    msg = str(err.value)
    assert "'geofence': missing; add a [geofence] table" in msg
    assert "'geofense' looks like a misspelling" in msg


def test_every_problem_of_a_file_is_reported():
    text = _mutate("duration_s = 2.0", "duration_s = -1").replace('kind = "eic"', 'kind = "x"')
    with pytest.raises(MissionError) as err:
        parse_mission(text)
    msg = str(err.value)
    assert msg.startswith("2 problems")
    assert "trajectory.duration_s" in msg and "controller.kind" in msg


# --- bounds: nothing in a file can make the ground station compute without bound ------------


def _options(kind: str, options: str) -> str:
    return _mutate('kind = "eic"', f'kind = "{kind}"\n[controller.options]\n{options}')


ABSURD = [
    (_options("mpcmb", "mpcmb_blocking = [1e9]"), "mpcmb_blocking", "integer"),
    (_options("mpcmb", "mpcmb_blocking = [5, 0]"), "mpcmb_blocking", "entry 2: must be ≥ 1"),
    (_options("mpcmb", "mpcmb_blocking = []"), "mpcmb_blocking", "1 to 100 entries"),
    (_options("mpcmb", f"mpcmb_blocking = {[1] * 101}"), "mpcmb_blocking", "100 entries"),
    # 60 coarse stages of 0.2 s = 12 s > the 8 s horizon
    (_options("mpcmb", "mpcmb_blocking = [30, 30]"), "controller", "longer than"),
    (_options("mpc", "horizon = 5000"), "controller.options.horizon = 5000", "GiB"),
    (_options("mpc", "horizon = 1"), "controller.options.horizon", "≥ 2"),
    (_options("eic", "horizon = 5001"), "controller.options.horizon", "≤ 5000"),
    (
        _mutate("min = [-1.0, -1.0, -0.2]", "min = [-1e308, -1.0, -0.2]"),
        "geofence.min",
        "≥ -100",
    ),
    (
        _mutate("position = [0.0, 0.0, 0.8]", "position = [0.0, 0.0, 1e308]"),
        "trajectory.position",
        "≤ 100",
    ),
    (
        _mutate('name = "t"', 'name = "t"\ndescription = "' + "x" * 10_000 + '"'),
        "description",
        "longer than 2000 characters",
    ),
    (_mutate('name = "t"', 'name = "' + "t" * 65 + '"'), "name", "longer than 64"),
    (
        _mutate('name = "t"', 'name = "t"\nuri = "mock://' + "0" * 300 + '"'),
        "uri",
        "longer than 256",
    ),
]


@pytest.mark.parametrize("text, field, hint", ABSURD)
def test_absurd_values_are_refused_naming_the_field(text, field, hint):
    with pytest.raises(MissionError) as err:
        parse_mission(text)
    msg = str(err.value)
    assert field in msg and hint in msg
    assert len(msg) < 1000  # the bad value is shown cut short


@pytest.mark.parametrize("text, field, hint", ABSURD)
def test_absurd_values_exit_2_from_the_cli_naming_the_field(tmp_path, text, field, hint):
    path = tmp_path / "m.toml"
    path.write_text(text)
    result = CliRunner().invoke(app, ["missions", "validate", str(path)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit)
    assert field in result.output and hint in result.output
    assert "Traceback" not in result.output
    result = CliRunner().invoke(app, ["fly", str(path), "--log", str(tmp_path / "f.mcap")])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit)
    assert field in result.output and hint in result.output
    assert not (tmp_path / "f.mcap").exists()


def _largest_mpc_horizon(axes: int) -> int:
    per_axis = BASE_MEMORY_BYTES + (MEMORY_LIMIT_BYTES - BASE_MEMORY_BYTES) / axes
    return largest_mpc_horizon(per_axis, TIME_LIMIT_S / axes)


def test_the_mpc_horizon_is_bounded_by_the_design_cost_of_the_axes_flown():
    """The largest MPC horizon the design estimate allows validates, a longer one is refused
    with the fix named; z-distance designs two axes, so it may have a longer one."""
    n3, n2 = _largest_mpc_horizon(3), _largest_mpc_horizon(2)
    assert n3 < n2
    assert parse_mission(_options("mpc", f"horizon = {n3}")).controller.options.horizon == n3
    with pytest.raises(MissionError) as err:
        parse_mission(_options("mpc", f"horizon = {n3 + 20}"))
    assert "mission field 'controller.options'" in str(err.value)
    assert f"use horizon <= {n3}" in str(err.value)
    zdistance = _options("mpc", f"horizon = {n3 + 20}").replace(
        'name = "t"', 'name = "t"\ncommand_mode = "zdistance"'
    )
    assert parse_mission(zdistance).controller.options.horizon == n3 + 20


def test_a_blocking_pattern_that_fills_the_horizon_exactly_validates():
    # 40 stages of 0.2 s = 8 s = 800 samples: the authors' pattern, stated explicitly
    m = parse_mission(_options("mpcmb", "mpcmb_blocking = [20, 20]"))
    assert m.controller.options.mpcmb_blocking == (20, 20)


def test_deep_nesting_is_a_mission_error():
    text = "format_version = 1\nx = " + "[" * 5000 + "]" * 5000
    with pytest.raises(MissionError, match="nested too deeply"):
        parse_mission(text)


def test_huge_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(MINIMAL + "#" + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(MissionError, match="larger than"):
        load_mission(path)


def test_binary_file_is_a_mission_error(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfe\x00format_version")
    with pytest.raises(MissionError, match="not UTF-8"):
        load_mission(path)


# --- fields carried through -------------------------------------------------------------------


def test_thrust_map_defaults_to_the_stock_firmware_and_is_carried_through():
    assert parse_mission(MINIMAL).vehicle.thrust_map is ThrustMap.COMPENSATED_21P
    for value in ThrustMap:
        text = _mutate("[geofence]", f'[vehicle]\nthrust_map = "{value.value}"\n[geofence]')
        assert parse_mission(text).vehicle.thrust_map is value


def test_options_default_to_the_controllers_own_defaults():
    m = parse_mission(MINIMAL)
    opts = m.controller.options
    # but for the z input box, which is the vehicle's (docs/control.md#vehicle-input-bounds)
    assert replace(opts, z_input_bounds=None) == ControllerOptions()
    assert opts.z_input_bounds == vehicle_z_bounds(m)
    lo, hi = opts.z_input_bounds
    # the stock 2.1+ ceiling through the map, 32 g: (F_max/m - g) on both sides
    ceiling = min(m.limits.max_thrust_n, ThrustCommandMap(m.vehicle.thrust_map).ceiling_n)
    assert hi == pytest.approx(ceiling / m.limits.mass_kg - 9.81) and lo == -hi
    assert 3.8 < hi < 5.0


def test_z_authority_is_carried_through_and_a_bad_value_names_the_choices():
    paper = parse_mission(_mutate("[geofence]", '[vehicle]\nz_authority = "paper"\n[geofence]'))
    assert paper.controller.options.z_input_bounds is None
    asym = parse_mission(_mutate("[geofence]", '[vehicle]\nz_authority = "asymmetric"\n[geofence]'))
    assert asym.controller.options.z_input_bounds[0] == -5.0  # the floor allows -g < -5
    with pytest.raises(MissionError, match="z_authority") as exc:
        parse_mission(_mutate("[geofence]", '[vehicle]\nz_authority = "loose"\n[geofence]'))
    assert "symmetric" in str(exc.value)


LEMNISCATE = MINIMAL.replace(
    """kind = "hover"
duration_s = 2.0
position = [0.0, 0.0, 0.8]""",
    """kind = "lemniscate"
duration_s = 20.0
omega = 0.5
centre = [0.1, -0.25]
height_m = 1.1""",
).replace("min = [-1.0, -1.0, -0.2]\nmax = [1.0, 1.0, 1.5]", "min = [-2, -2, 0]\nmax = [3, 2, 2.2]")


def test_lemniscate_takes_a_centre_and_a_height():
    m = parse_mission(LEMNISCATE)
    t = np.linspace(0.0, 20.0, 2001)
    pos, _ = m.trajectory.sample(t)
    w = 0.5
    # x = c_x + 1.8 cos ωt, y = c_y + 0.75 sin 2ωt, height = h - 0.8 cos 3ωt
    np.testing.assert_allclose(pos[:, 0], 0.1 + 1.8 * np.cos(w * t), atol=1e-12)
    np.testing.assert_allclose(pos[:, 1], -0.25 + 0.75 * np.sin(2 * w * t), atol=1e-12)
    np.testing.assert_allclose(pos[:, 2], 1.1 - 0.8 * np.cos(3 * w * t), atol=1e-12)
    np.testing.assert_allclose(m.takeoff.start, [0.1 + 1.8, -0.25, 1.1 - 0.8])


def test_lemniscate_defaults_are_the_papers_reference():
    text = LEMNISCATE.replace("centre = [0.1, -0.25]\nheight_m = 1.1\n", "")
    m = parse_mission(text)
    t = np.linspace(0.0, 20.0, 201)
    pos, _ = m.trajectory.sample(t)
    np.testing.assert_allclose(pos[:, 2], 1.0 - 0.8 * np.cos(1.5 * t), atol=1e-12)
    np.testing.assert_allclose(pos[:, 0], 1.8 * np.cos(0.5 * t), atol=1e-12)


# --- the CLI ----------------------------------------------------------------------------------


def test_validate_takes_several_files_and_names_the_bad_ones(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_mutate("duration_s = 2.0", "duraton_s = 2.0"))
    good = MISSIONS[0]
    result = CliRunner().invoke(app, ["missions", "validate", str(good), str(bad), str(MAIN)])
    assert result.exit_code == 2
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert f"{good}: ok" in result.output and f"{MAIN}: ok" in result.output
    assert f"{bad}: error:" in result.output
    assert "trajectory.duraton_s" in result.output
    assert "1 of 3 mission files do not validate" in result.output
    assert "Traceback" not in result.output


def test_validate_every_shipped_mission_in_one_call():
    result = CliRunner().invoke(app, ["missions", "validate", *map(str, MISSIONS)])
    assert result.exit_code == 0, result.output
    assert result.output.count(": ok") == len(MISSIONS)


@pytest.mark.parametrize(
    "content",
    [
        "format_version = 1\nx = " + "[" * 5000 + "]" * 5000,
        MINIMAL.replace("[geofence]", "[geofence]\n" + "a." * 2000 + "b = 1"),
        "\x00\x01",
        MINIMAL.replace(
            "[controller]", "[controller]\noptions = " + "{a = " * 500 + "1" + "}" * 500
        ),
    ],
    ids=["deep-list", "deep-dotted-key", "binary", "deep-inline-table"],
)
def test_crafted_files_exit_2_without_a_traceback(tmp_path, content):
    path = tmp_path / "m.toml"
    path.write_text(content)
    result = CliRunner().invoke(app, ["missions", "validate", str(path)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit)


def test_schema_is_json_schema_with_every_table_and_the_bounds(tmp_path):
    result = CliRunner().invoke(app, ["missions", "schema"])
    assert result.exit_code == 0
    doc = json.loads(result.output)
    assert doc == MissionFile.model_json_schema()
    assert set(doc["required"]) == {
        "format_version",
        "name",
        "trajectory",
        "controller",
        "geofence",
    }
    assert doc["additionalProperties"] is False
    props = doc["properties"]
    assert props["description"]["maxLength"] == 2000
    options = doc["$defs"]["ControllerOptionsSection"]["properties"]
    assert options["mpcmb_blocking"]["maxItems"] == 100
    assert options["mpcmb_blocking"]["items"]["minimum"] == 1
    out = tmp_path / "mission.schema.json"
    result = CliRunner().invoke(app, ["missions", "schema", "--out", str(out)])
    assert result.exit_code == 0 and json.loads(out.read_text()) == doc


def test_schema_defaults_are_the_documented_defaults():
    """missions/hover.toml spells out every key with its default: the schema's defaults agree."""
    import tomllib

    doc = MissionFile.model_json_schema()
    hover = tomllib.loads(MAIN.with_name("hover.toml").read_text())
    for section in ("landing", "limits", "failsafe"):
        ref = doc["properties"][section]["$ref"].split("/")[-1]
        defaults = {k: v["default"] for k, v in doc["$defs"][ref]["properties"].items()}
        assert defaults == hover[section], section


def test_docs_name_every_key_of_the_schema():
    """docs/contracts.md#mission-files documents every key the schema accepts."""
    doc = (MAIN.parent.parent / "docs" / "contracts.md").read_text()
    section = doc[doc.index("## Mission files") :]
    section = section[: section.index("\n## ", 5)] if "\n## " in section[5:] else section
    schema = MissionFile.model_json_schema()
    keys = set(schema["properties"])
    for definition in schema["$defs"].values():
        keys |= set(definition.get("properties", {}))
    headings = {
        w.strip(",")
        for line in section.splitlines()
        if line.startswith("### ")
        for w in line.split()[1:]
    }

    def documented(key: str) -> bool:
        return key in headings or re.search(rf"`([a-z_]+\.)?{key}[`. ]", section) is not None

    assert [k for k in sorted(keys) if not documented(k)] == []


# --- fuzzing: whatever a file holds, the answer is a Mission or a MissionError ---------------

_HOVER_LINES = MAIN.with_name("hover.toml").read_text().splitlines()
_values = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda x: (
            "nan" if x != x else ("inf" if x == math.inf else "-inf" if x == -math.inf else repr(x))
        )
    ),
    st.sampled_from(
        ["true", '""', '"x"', "[]", "[1, 2]", "[[1]]", "{a = 1}", "1979-05-27", "[1e9]"]
    ),
    st.lists(st.integers(min_value=-3, max_value=10**6), max_size=30).map(str),
    st.text(max_size=20),
)


@settings(max_examples=200, deadline=None)
@given(
    edits=st.lists(
        st.tuples(
            st.integers(min_value=0, max_value=len(_HOVER_LINES) - 1),
            st.sampled_from(["value", "drop", "copy", "key"]),
            _values,
        ),
        min_size=1,
        max_size=4,
    )
)
def test_mutated_missions_validate_or_name_a_problem(edits):
    lines = list(_HOVER_LINES)
    for index, action, value in edits:
        i = index % len(lines)
        key, sep, _ = lines[i].partition("=")
        if action == "value" and sep:
            lines[i] = f"{key}= {value}"
        elif action == "drop":
            del lines[i]
        elif action == "copy":
            lines.insert(i, lines[i])
        elif action == "key" and sep:
            lines[i] = f"{value} = 1"
        if not lines:
            lines = ["x = 1"]
    try:
        m = parse_mission("\n".join(lines))
    except MissionError as exc:
        assert str(exc)
    else:
        assert m.geofence.contains(m.takeoff.start)


def test_committed_schema_is_the_generated_one():
    """missions/mission.schema.json (named by each shipped mission's #:schema line) is current."""
    committed = json.loads((MAIN.parent / "mission.schema.json").read_text())
    assert committed == MissionFile.model_json_schema()
    for path in MISSIONS:
        assert path.read_text().startswith("#:schema ./mission.schema.json\n"), path.name


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ('[vehicle]\nthrust_map = "compensated"\n', "vehicle.thrust_map"),
        ("[vehicle]\ncalibrate_thrust = 1\n", "vehicle.calibrate_thrust"),
        ("[vehicle]\nmotor_lag_s = -0.1\n", "vehicle.motor_lag_s"),
        ("[vehicle]\ncompensate_motor_lag = 0\n", "vehicle.compensate_motor_lag"),
        ("[vehicle]\nmotor_lag_s = 0.05\nmotor_lag_target_s = 0.1\n", "motor_lag_target_s"),
    ],
)
def test_bad_vehicle_values_exit_2_naming_the_field(tmp_path, table, field):
    path = tmp_path / "m.toml"
    path.write_text(_mutate("[geofence]", table + "[geofence]"))
    for cmd in (["missions", "validate", str(path)], ["fly", str(path), "--uri", "mock://0"]):
        result = CliRunner().invoke(app, cmd)
        assert result.exit_code == 2, result.output
        assert field in result.output and "Traceback" not in result.output
