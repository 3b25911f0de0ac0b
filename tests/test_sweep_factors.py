"""The plant factors of the sweeps (Lighthouse bias, wind gusts, battery sag, thrust and mass
mismatch) and the link-delay estimate behind ``latency_s = "auto"``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.model import Axis
from groundstation.core.errors import UserInputError
from groundstation.drivers.base import LinkTiming
from groundstation.drivers.mock.faults import parse_mock_uri
from groundstation.flight.design_hash import design_metadata
from groundstation.flight.link_delay import LinkDelayError, estimate_link_delay
from groundstation.sim.quadrotor import Quadrotor, QuadrotorParams
from groundstation.sim.runner import SimConfig, simulate
from groundstation.sweep.runs import expand
from groundstation.sweep.spec import load_sweep
from groundstation.trajectory import named_trajectory


def _sweep(tmp_path: Path, plant: str, factors: str) -> Path:
    p = tmp_path / "s.toml"
    mission = Path(__file__).parents[1] / "missions" / "lab_lemniscate_eic.toml"
    p.write_text(
        f'name = "f"\nplant = "{plant}"\ncontrollers = ["eic"]\nseeds = [0]\n'
        f'duration_s = 1.0\nmission = "{mission}"\n[factors]\n{factors}\n',
        encoding="utf-8",
    )
    return p


@pytest.mark.parametrize(
    ("plant", "factors", "message"),
    [
        ("planar", "battery_r_ohm = [0.3]", "factors.battery_r_ohm needs plant = mock"),
        ("planar", "wind_gust_mps = [2.0]", "factors.wind_gust_mps needs plant = 3d or mock"),
        ("mock", "lighthouse_bias_m = [0.05]", "needs plant = planar or 3d"),
        ("planar", "thrust_scale = [0.9]", "factors.thrust_scale needs plant = 3d or mock"),
        ("3d", "wind_gust = [2.0]", "factors.wind_gust is called factors.wind_gust_mps"),
        ("3d", "battery_sag = [0.3]", "is called factors.battery_r_ohm"),
        ("3d", "compensation = ['yes']", "factors.compensation.0"),
    ],
)
def test_factor_on_a_plant_that_cannot_vary_it_is_refused(
    tmp_path: Path, plant: str, factors: str, message: str
) -> None:
    with pytest.raises(UserInputError, match=message.replace(".", r"\.")):
        load_sweep(_sweep(tmp_path, plant, factors))


def test_new_factors_expand_and_keep_the_old_run_ids(tmp_path: Path) -> None:
    """A factor at its nominal level does not enter the run id: sweeps run before the factor
    existed resume into the same folder."""
    base, _ = load_sweep(_sweep(tmp_path, "mock", "latency_ms = [20]"))
    more, m = load_sweep(
        _sweep(
            tmp_path,
            "mock",
            "latency_ms = [20]\nmass_scale = [1.0, 1.2]\nwind_gust_mps = [0.0, 3.0]\n"
            "battery_r_ohm = [0.12, 0.4]\ncompensation = [false, true, 'auto']",
        )
    )
    runs = expand(more, m)
    assert len(runs) == more.n_runs == 24
    (nominal,) = expand(base, m)
    same = [r for r in runs if r.mass_scale == 1.0 and r.wind_gust_mps == 0.0]
    same = [r for r in same if r.battery_r_ohm == 0.12 and not r.compensation]
    assert [r.run_id for r in same] == [nominal.run_id]
    assert len({r.run_id for r in runs}) == 24
    auto = [r for r in runs if r.latency_auto]
    assert len(auto) == 8 and all(r.compensation and r.latency_s == "auto" for r in auto)


def test_mock_uri_wind_and_battery_options() -> None:
    f = parse_mock_uri("mock://0?wind_gust_mps=3&battery_r_ohm=0.4&mass_scale=1.2").faults
    assert f.wind_gust_mps == 3.0 and f.battery_r_ohm == 0.4
    assert f.plant_params().gust_peak == 3.0
    assert f.plant_params().mass == pytest.approx(1.2 * QuadrotorParams().mass)
    for bad in ("wind_gust_mps=-1", "battery_r_ohm=5"):
        with pytest.raises(UserInputError, match=bad.split("=")[0]):
            parse_mock_uri(f"mock://0?{bad}")


def test_battery_resistance_sags_the_voltage_under_load() -> None:
    from groundstation.drivers.mock.firmware import SimulatedCrazyflie

    volts = []
    for r in (0.12, 0.4):
        cf = SimulatedCrazyflie(faults=parse_mock_uri(f"mock://0?battery_r_ohm={r}").faults)
        cf.battery.step(4 * 40000.0, 0.01)  # about hover: ΣPWM of four motors
        volts.append(cf.battery.voltage)
        assert cf.battery.resistance == r
    current = 0.1 + 6.5 * (40000.0 / 65535.0) ** 1.5
    assert volts[0] - volts[1] == pytest.approx((0.4 - 0.12) * current)


def test_gust_shape_and_its_force() -> None:
    """One 1 − cos gust of peak A per period from t = period on, 0 between; at rest the
    drag makes it a force k_d w."""
    prm = QuadrotorParams(gust_peak=3.0, gust_period=4.0, gust_duration=2.0)
    quad = Quadrotor(prm, seed=5, noise=False)
    assert quad.wind(1.0) == (0.0, 0.0) and quad.wind(4.0) == (0.0, 0.0)
    assert math.hypot(*quad.wind(5.0)) == pytest.approx(3.0)  # mid-gust
    assert math.hypot(*quad.wind(4.5)) == pytest.approx(1.5)
    assert quad.wind(6.5) == (0.0, 0.0)  # between gusts
    assert quad.wind(5.0) != quad.wind(9.0)  # each gust its own direction
    assert Quadrotor(prm, seed=5).wind(5.0) == quad.wind(5.0)  # seeded
    assert Quadrotor(QuadrotorParams(), seed=5).wind(5.0) == (0.0, 0.0)


def test_gusts_push_the_3d_hover_in_proportion_to_their_speed() -> None:
    """Linear drag: the gust force is k_d w, so once in hover the deviation it causes grows
    linearly with the peak speed."""
    import numpy as np

    traj = named_trajectory("hover", omega=0.6, duration=8.0, model="3d")
    spread = []
    for peak in (0.0, 2.0, 4.0):
        r = simulate(SimConfig(ControllerKind.EIC, "3d", traj, wind_gust_mps=peak))
        spread.append(float(np.hypot(r.position[400:, 0].std(), r.position[400:, 1].std())))
    assert spread[1] > 10 * spread[0]
    assert spread[2] / spread[1] == pytest.approx(2.0, rel=0.1)


def test_lighthouse_bias_is_invisible_to_the_measured_ise_but_not_to_the_true_one() -> None:
    """A constant offset b of the measured position: in hover the loop brings the measured
    position onto the reference, so the true one settles b away on each axis."""
    traj = named_trajectory("hover", omega=0.6, duration=6.0, model="planar")
    plain = simulate(SimConfig(ControllerKind.EIC, "planar", traj))
    assert plain.metrics.extra["ISE_true"] == pytest.approx(plain.metrics.ISE)  # no noise
    b = 0.05
    biased = simulate(SimConfig(ControllerKind.EIC, "planar", traj, lighthouse_bias_m=b))
    last = slice(-100, None)  # the last second
    measured = biased.state[last, :, 0] - biased.reference[last, :, 0]
    true = (biased.position - biased.reference_position)[last, 1:]  # world y, z
    assert abs(measured).max() < 0.005
    assert true.mean(axis=0) == pytest.approx([-b, -b], abs=0.005)
    assert biased.metrics.extra["ISE_true"] > plain.metrics.extra["ISE_true"] + 2 * b * b * 1.0


def test_thrust_mismatch_acts_on_the_3d_plant() -> None:
    """True thrust s times the map's: in steady hover the z controller's acceleration makes
    up the difference, u_z = g (1/s - 1), and the vehicle hangs below (s < 1) or above."""
    traj = named_trajectory("hover", omega=0.6, duration=6.0, model="3d")
    for s, side in ((0.85, -1.0), (1.15, 1.0)):
        r = simulate(SimConfig(ControllerKind.EIC, "3d", traj, thrust_scale=s))
        u_z = float(r.u[-100:, 2].mean())  # the last second
        assert u_z == pytest.approx(9.81 * (1.0 / s - 1.0), rel=0.02)
        assert side * float((r.state[-100:, 2, 0] - r.reference[-100:, 2, 0]).mean()) > 0.03


def test_sim_auto_latency_is_the_plant_delay() -> None:
    traj = named_trajectory("lemniscate", omega=0.6, duration=3.0, model="planar")
    cfg = {"plant_delay_s": 0.04, "noise": True, "seed": 1}
    auto = simulate(SimConfig(ControllerKind.EIC, "planar", traj, latency_s="auto", **cfg))
    known = simulate(SimConfig(ControllerKind.EIC, "planar", traj, latency_s=0.04, **cfg))
    assert auto.metrics.extra["latency_s"] == 0.04
    assert auto.metrics.extra["latency_mode"] == "auto"
    assert auto.metrics.ISE == known.metrics.ISE


def _timing(ages: list[float], offset: float | None, rtt: float = math.nan) -> LinkTiming:
    tau = [0.01 * i for i in range(len(ages))]
    return LinkTiming(
        firmware_s=tuple(tau),
        received_s=tuple(t + a + (offset or 0.0) for t, a in zip(tau, ages, strict=True)),
        clock_offset_s=offset,
        round_trip_s=rtt,
    )


def test_link_delay_from_the_log_timestamps_is_twice_the_median_age() -> None:
    ages = [0.020] * 30 + [0.030] * 5 + [0.5]  # queueing and one late packet
    est = estimate_link_delay(_timing(ages, offset=0.0, rtt=0.003))
    assert est.method == "log timestamps" and est.samples == 36
    assert est.downlink_s == pytest.approx(0.020) and est.latency_s == pytest.approx(0.040)
    # a known clock offset is taken out
    assert estimate_link_delay(_timing(ages, offset=12.5)).latency_s == pytest.approx(0.040)


def test_link_delay_without_a_common_clock_is_the_round_trip() -> None:
    est = estimate_link_delay(_timing([0.02] * 30, offset=None, rtt=0.012))
    assert est.method == "round trip" and est.latency_s == pytest.approx(0.012)
    assert est.downlink_s == pytest.approx(0.006)
    with pytest.raises(LinkDelayError, match="give the delay in seconds"):
        estimate_link_delay(_timing([0.02] * 30, offset=None))
    with pytest.raises(LinkDelayError):
        estimate_link_delay(_timing([0.02] * 3, offset=0.0))  # too few samples


def test_design_hash_names_auto_and_the_value_used() -> None:
    axes = (Axis.X, Axis.Y, Axis.Z)
    opts = ControllerOptions()

    def h(**kw: object) -> str:
        return design_metadata(ControllerKind.EIC, axes, opts, **kw)["design_hash"]  # type: ignore[arg-type]

    numeric, pending = h(latency_s=0.04), h(latency_s="auto")
    used, other = h(latency_s=0.04, latency_auto=True), h(latency_s=0.05, latency_auto=True)
    assert len({h(), numeric, pending, used, other}) == 5
    meta = design_metadata(ControllerKind.EIC, axes, opts, latency_s=0.04, latency_auto=True)
    assert meta["latency_s"] == "0.04" and meta["latency_mode"] == "auto"


def test_auto_latency_on_the_lockstep_mock_finds_the_loop_delay(tmp_path: Path) -> None:
    """``mock://0?lockstep=1&latency_ms=20`` delays the pose 20 ms down and the setpoint
    20 ms up: "auto" measures the 40 ms loop delay from the log's firmware timestamps and
    flies exactly as the numeric setting of that delay (the same number of ticks)."""
    from groundstation.sweep.runs import execute

    spec, m = load_sweep(
        _sweep(tmp_path, "mock", "latency_ms = [20]\ncompensation = [true, 'auto']")
    )
    known, auto = sorted(expand(spec, m), key=lambda r: r.latency_auto)
    rows = [execute(r) for r in (known, auto)]
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    assert rows[0]["latency_s"] == pytest.approx(0.04)
    assert rows[1]["latency_s"] == pytest.approx(0.04, abs=0.001)
    assert rows[1]["ISE"] == rows[0]["ISE"] and rows[1]["violations"] == 0
    assert rows[1]["design_hash"] != rows[0]["design_hash"]


def test_seeds_option_runs_a_subset_with_the_full_sweeps_run_ids(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from groundstation.cli import app

    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "s"\nplant = "planar"\ncontrollers = ["lqr"]\nseeds = [0, 1, 2]\n'
        "duration_s = 0.5\n",
        encoding="utf-8",
    )
    out = tmp_path / "o"
    runner = CliRunner()
    part = runner.invoke(app, ["bench", "sweep", str(spec), "--out", str(out), "--seeds", "1"])
    assert part.exit_code == 0, part.output
    full_ids = {r.run_id for r in expand(*load_sweep(spec))}
    (done,) = [p.stem for p in (out / "runs").glob("*.json")]
    assert done in full_ids
    rest = runner.invoke(app, ["bench", "sweep", str(spec), "--out", str(out), "--no-report"])
    assert rest.exit_code == 0 and "1 already finished" in rest.output
    bad = runner.invoke(app, ["bench", "sweep", str(spec), "--out", str(out), "--seeds", "7"])
    assert bad.exit_code == 2 and "--seeds" in bad.output
