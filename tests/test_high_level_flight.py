"""The high-level commander and the on-board position controller flown through cflib's
public API against mock:// in lock-step; the true path (the plant's state) is checked."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.mem import CompressedSegment, CompressedStart, MemoryElement, Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from groundstation.drivers.mock import get_clock, get_simulated_crazyflie, register_mock_driver
from groundstation.sim.planner import poly7_nojerk

register_mock_driver()


class Flight:
    """A lock-step connection: advance simulated time and record the true path."""

    def __init__(self, scf: SyncCrazyflie, n: int = 0) -> None:
        self.cf = scf.cf
        self.clock = get_clock(n)
        self.sim = get_simulated_crazyflie(n)
        self.path: list[tuple[float, np.ndarray]] = []

    def run(self, seconds: float) -> None:
        t_end = self.clock.now() + seconds
        while self.clock.now() < t_end - 1e-9:
            self.clock.sleep_until(min(t_end, self.clock.now() + 0.01))
            self.path.append((self.clock.now(), self.sim.true_state().position.copy()))

    def position(self) -> np.ndarray:
        return self.sim.true_state().position

    def between(self, t0: float, t1: float) -> list[tuple[float, np.ndarray]]:
        return [(t, p) for t, p in self.path if t0 <= t <= t1]


def _upload(cf: Crazyflie, trajectory: list, addr: int = 0) -> None:
    [mem] = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
    mem.trajectory = trajectory
    assert mem.write_data_sync(start_addr=addr)


X_LEG = poly7_nojerk(3.0, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0)  # 0.6 m along x in 3 s
Y_LEG = poly7_nojerk(3.0, 0.0, 0.0, 0.0, -0.3, 0.0, 0.0)


def _reference(t: float) -> np.ndarray:
    t = min(max(t, 0.0), 3.0)
    return np.array([sum(c * t**i for i, c in enumerate(p)) for p in (X_LEG, Y_LEG)])


def test_takeoff_goto_trajectory_land_true_path():
    with SyncCrazyflie("mock://0?lockstep=1&seed=3", cf=Crazyflie()) as scf:
        f = Flight(scf)
        cf = f.cf
        hl = cf.high_level_commander
        f.run(0.5)
        assert f.position()[2] == 0.0
        hl.takeoff(0.5, 2.0)
        f.run(4.0)
        assert f.position()[2] == pytest.approx(0.5, abs=0.06)
        assert np.abs(f.position()[:2]).max() < 0.05  # straight up
        hl.go_to(0.4, 0.2, 0.7, 0.0, 2.5)
        f.run(4.5)
        assert f.position() == pytest.approx([0.4, 0.2, 0.7], abs=0.07)
        up = np.array([p for _, p in f.between(5.0, 9.0)])
        assert up[:, 2].min() > 0.4  # no dip on the way

        zero = [0.0] * 8
        piece = Poly4D(
            3.0,
            Poly4D.Poly(list(X_LEG)),
            Poly4D.Poly(list(Y_LEG)),
            Poly4D.Poly(zero),
            Poly4D.Poly(zero),
        )
        _upload(cf, [piece])
        hl.define_trajectory(3, 0, 1)
        start = f.position().copy()
        t0 = f.clock.now()
        hl.start_trajectory(3, relative_position=True)
        f.run(5.0)
        errs = [np.abs(p[:2] - start[:2] - _reference(t - t0)).max() for t, p in f.path if t >= t0]
        # the position PID (Kp = 2 /s, no velocity feed-forward) lags by v/Kp: at the peak
        # speed of the leg (35/16 of the mean, 0.49 m/s) about 0.25 m
        v_peak = 35.0 / 16.0 * math.hypot(0.6, 0.3) / 3.0
        assert max(errs) < v_peak / 2.0 + 0.03
        assert max(errs) > 0.5 * v_peak / 2.0  # and it does lag: the controller is a PID
        assert f.position()[:2] - start[:2] == pytest.approx([0.6, -0.3], abs=0.05)
        assert f.position()[2] == pytest.approx(start[2], abs=0.07)  # relative: z kept

        hl.land(0.0, 2.5)
        f.run(4.0)
        assert f.position()[2] == 0.0
        assert not f.sim.true_state().crashed
        assert f.sim.quad.total_pwm == 0.0  # landing ends with the motors off
        assert f.position()[:2] - start[:2] == pytest.approx([0.6, -0.3], abs=0.06)


def test_reversed_and_time_scaled_trajectory_and_compressed():
    with SyncCrazyflie("mock://0?lockstep=1&seed=4", cf=Crazyflie()) as scf:
        f = Flight(scf)
        cf = f.cf
        hl = cf.high_level_commander
        hl.takeoff(0.6, 2.0)
        f.run(4.0)
        zero = [0.0] * 8
        piece = Poly4D(
            2.0,
            Poly4D.Poly(list(poly7_nojerk(2.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0))),
            Poly4D.Poly(zero),
            Poly4D.Poly([0.6] + [0.0] * 7),
            Poly4D.Poly(zero),
        )
        _upload(cf, [piece])
        hl.define_trajectory(0, 0, 1)
        x0 = f.position()[0]
        t0 = f.clock.now()
        hl.start_trajectory(0, time_scale=2.0, relative_position=True)  # 4 s instead of 2
        f.run(2.0)
        halfway = f.position()[0] - x0
        assert 0.1 < halfway < 0.4  # at half time, about half way (the PID lags)
        f.run(4.0)
        assert f.position()[0] - x0 == pytest.approx(0.5, abs=0.05)
        assert f.clock.now() - t0 > 4.0
        # reversed and absolute: from the trajectory's end (0.5) back to its start (0.0)
        hl.go_to(0.5, 0.0, 0.6, 0.0, 2.0)
        f.run(3.0)
        hl.start_trajectory(0, reversed=True)
        f.run(4.0)
        assert f.position()[:2] == pytest.approx([0.0, 0.0], abs=0.05)

        # compressed: start point, a linear x leg and a cubic Bézier y leg
        data = [
            CompressedStart(0.0, 0.0, 0.6, 0.0),
            CompressedSegment(3.0, [0.4], [0.0, 0.3, 0.3], [], []),
        ]
        _upload(cf, data, addr=1000)
        hl.define_trajectory(1, 1000, len(data), type=hl.TRAJECTORY_TYPE_POLY4D_COMPRESSED)
        hl.start_trajectory(1)
        f.run(5.0)
        assert f.position() == pytest.approx([0.4, 0.3, 0.6], abs=0.06)
        # the firmware refuses time scales and reversal for compressed trajectories
        hl.start_trajectory(1, time_scale=2.0)
        hl.start_trajectory(1, reversed=True)
        f.run(1.0)
        assert f.position() == pytest.approx([0.4, 0.3, 0.6], abs=0.06)


def _raw(cf: Crazyflie, fmt: str, *values: float) -> None:
    pk = CRTPPacket()
    pk.set_header(CRTPPort.SETPOINT_HL, 0)
    pk.data = struct.pack(fmt, *values)
    cf.send_packet(pk)


def test_velocity_takeoff_and_land_group_masks_and_stop():
    with SyncCrazyflie("mock://0?lockstep=1&seed=5", cf=Crazyflie()) as scf:
        f = Flight(scf)
        cf = f.cf
        hl = cf.high_level_commander
        cf.param.set_value("hlCommander.groupmask", 0b0010)
        f.run(0.2)
        hl.takeoff(0.5, 1.0, group_mask=0b0100)  # not our group: ignored
        f.run(2.0)
        assert f.position()[2] == 0.0
        # takeoff with velocity (command 9): 0.4 m relative at 0.2 m/s takes 2 s
        _raw(cf, "<BBf?f?f", 9, 0b0010, 0.4, True, 0.0, True, 0.2)
        finished = 1 << 9  # supervisor.info: the high-level trajectory is finished
        f.run(1.95)
        assert not f.sim.supervisor_bits() & finished
        f.run(0.1)
        assert f.sim.supervisor_bits() & finished
        f.run(2.0)
        assert f.position()[2] == pytest.approx(0.4, abs=0.05)
        # land with velocity (command 10) at the default speed, hlCommander.vland = 0.5 m/s:
        # the descent is planned to take |0 - z|/0.5 s and the motors stop when it ends
        z0 = f.sim.high_level.pos[2]
        t0 = f.clock.now()
        _raw(cf, "<BBf?f?f", 10, 0, 0.0, False, 0.0, True, 0.0)
        while f.sim.quad.total_pwm > 0.0:
            f.run(0.01)
        assert f.clock.now() - t0 == pytest.approx(z0 / 0.5, abs=0.03)
        f.run(1.0)
        assert f.position()[2] == 0.0
        hl.takeoff(0.5, 1.5)
        f.run(3.0)
        hl.stop()  # motors off in the air: it falls
        f.run(0.05)
        assert f.sim.quad.total_pwm == 0.0


def test_low_level_setpoint_takes_over_and_notify_stop_hands_back():
    with SyncCrazyflie("mock://0?lockstep=1&seed=6", cf=Crazyflie()) as scf:
        f = Flight(scf)
        cf = f.cf
        hl = cf.high_level_commander
        cf.param.set_value("commander.enHighLevel", 1)  # what Bitcraze's examples do
        hl.takeoff(0.5, 2.0)
        f.run(3.0)
        for _ in range(200):
            cf.commander.send_position_setpoint(0.3, 0.0, 0.5, 0.0)
            f.run(0.01)
        assert f.position()[0] == pytest.approx(0.3, abs=0.05)
        assert f.sim.high_level.planner.is_stopped  # the low-level setpoint stopped it
        cf.commander.send_notify_setpoint_stop()
        hl.go_to(0.0, 0.3, 0.5, 0.0, 2.0)  # planned from the current state
        f.run(3.5)
        assert f.position() == pytest.approx([0.0, 0.3, 0.5], abs=0.06)
        bits = f.sim.supervisor_bits()
        assert bits & (1 << 8) and bits & (1 << 9)  # high level active, trajectory finished


def test_far_position_setpoint_takes_off_and_arrives():
    """From rest on the floor straight to (1, 1, 0.7): the vehicle tips on its feet, lifts
    off and flies there at the position controller's speed limit (1 m/s)."""
    with SyncCrazyflie("mock://0?lockstep=1&seed=7", cf=Crazyflie()) as scf:
        f = Flight(scf)
        target = np.array([1.0, 1.0, 0.7])
        for _ in range(60):  # 6 s at 10 Hz
            f.cf.commander.send_position_setpoint(*target, 0.0)
            f.run(0.1)
        st = f.sim.true_state()
        assert st.position == pytest.approx(target, abs=0.1)
        assert not st.crashed and not f.sim.supervisor.tumbled
        speeds = [
            np.linalg.norm(b[1][:2] - a[1][:2]) / (b[0] - a[0])
            for a, b in zip(f.path, f.path[10::10], strict=False)
        ]
        assert max(speeds) < 1.0 * 1.1 * math.sqrt(2) + 0.2  # xyVelMax per body axis


def test_spiral_flies_the_arc_and_turns():
    """cflib's ``spiral`` (command 11): a quarter turn counter-clockwise at r = 0.3 m,
    climbing 0.2 m in 4 s, from yaw 0 forward: the arc about the point 0.3 m to the left
    ends 0.3 m ahead and 0.3 m left, heading 90°; the true path keeps to the circle (the
    straight chord would pass 9 cm inside it half way)."""
    with SyncCrazyflie("mock://0?lockstep=1&seed=8", cf=Crazyflie()) as scf:
        f = Flight(scf)
        hl = f.cf.high_level_commander
        hl.takeoff(0.5, 2.0)
        f.run(4.0)
        start = f.position().copy()
        centre = start[:2] + np.array([0.0, 0.3])
        t0 = f.clock.now()
        hl.spiral(math.pi / 2, 0.3, 0.3, 0.2, 4.0)
        f.run(6.0)
        end = f.position()
        assert end == pytest.approx(start + np.array([0.3, 0.3, 0.2]), abs=0.06)
        assert f.sim.true_state().rpy[2] == pytest.approx(math.pi / 2, abs=0.1)
        arc = [p for t, p in f.path if t0 + 1.0 <= t <= t0 + 4.0]
        radii = [np.linalg.norm(p[:2] - centre) for p in arc]
        assert min(radii) > 0.3 - 0.04 and max(radii) < 0.3 + 0.04
        heights = [p[2] for p in arc]
        assert min(np.diff(heights)) > -0.005  # climbs all along
        assert heights[-1] - heights[0] > 0.1
