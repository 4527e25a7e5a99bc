"""The simulated driver pair (base, gas sensor) and pose source on the plume world and a simulated clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.errors import DeviceReportedError, DeviceTimeoutError, DriverStateError, InvalidReadingError
from drivers.interfaces import BaseStatus, GasSample, GasSensor, PoseSource, RobotBase
from fieldste.scenarios import Scenario
from fieldste.units import mg_m3_to_ppm
from sim.clock import SimClock
from sim.sim_drivers import LIMO_FAULT_BITS, SimBase, SimGasSensor, SimPoseSource, fault_names
from sim.world import PlumeWorld

SCENARIO = Scenario(source_xy_m=(5.0, 5.0), start_xy_m=(1.0, 1.0), q_mg_s=200.0, tau_s=100.0, D_m2_s=0.2,
                    V_m_s=0.1, chi_deg=90.0, seed=3)


@pytest.fixture
def world():
    return PlumeWorld(SCENARIO, background_ppm=420.0, temperature_c=22.0)


@pytest.fixture
def clock():
    return SimClock()


@pytest.fixture
def base(world, clock):
    b = SimBase(world, clock)
    yield b
    b.close()


def drive(base: SimBase, clock: SimClock, v: float, w: float, duration_s: float, tick_s: float = 0.1) -> None:
    end = clock.now() + duration_s
    while clock.now() < end - 1e-9:
        base.command_velocity(v, w)
        clock.sleep(min(tick_s, end - clock.now()))


# --- base


def test_base_does_nothing_before_open(world, clock):
    b = SimBase(world, clock)
    assert isinstance(b, RobotBase)
    with pytest.raises(DriverStateError, match="before open"):
        b.status()
    clock.sleep(1.0)
    assert world.robot.get() == (1.0, 1.0, 0.0)


def test_base_refuses_motion_before_arm(base, clock, world):
    base.open()
    with pytest.raises(DriverStateError, match="before arm"):
        base.command_velocity(0.2, 0.0)
    clock.sleep(1.0)
    assert world.robot.get() == (1.0, 1.0, 0.0)
    assert base.status().armed is False


def test_armed_base_drives_straight_along_its_heading(base, clock, world):
    base.open()
    base.arm()
    drive(base, clock, 0.5, 0.0, 2.0)
    x, y, yaw = world.robot.get()
    assert (x, y, yaw) == pytest.approx((2.0, 1.0, 0.0))
    st = base.status()
    assert isinstance(st, BaseStatus) and st.moving and st.linear_mps == pytest.approx(0.5)
    assert st.stamp_s == pytest.approx(2.0)


def test_base_turns_and_follows_an_arc(base, clock, world):
    base.open()
    base.arm()
    drive(base, clock, 0.0, 0.5, 2.0)
    assert world.robot.get() == pytest.approx((1.0, 1.0, 1.0))
    world.robot.set(0.0, 0.0, 0.0)
    drive(base, clock, 0.5, 0.5, math.pi)       # a quarter circle of radius v/w = 1 m
    assert world.robot.get() == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-4)


def test_base_clips_commands_to_its_limits(world, clock):
    with SimBase(world, clock, max_linear_mps=0.3, max_angular_radps=0.4) as b:
        b.arm()
        b.command_velocity(5.0, -5.0)
        clock.sleep(0.1)
        st = b.status()
        assert (st.linear_mps, st.angular_radps) == pytest.approx((0.3, -0.4))


def test_base_ramps_velocity_at_its_acceleration_limit(world, clock):
    with SimBase(world, clock, max_linear_accel_mps2=0.5) as b:
        b.arm()
        b.command_velocity(1.0, 0.0)
        clock.sleep(0.5)
        assert b.status().linear_mps == pytest.approx(0.25)
        assert world.robot.get()[0] == pytest.approx(1.0 + 0.5 * 0.5 * 0.5**2)
        b.stop()
        clock.sleep(0.2)
        assert b.status().linear_mps == pytest.approx(0.15)
        clock.sleep(1.0)
        assert not b.status().moving


def test_stop_and_disarm_halt_the_base(base, clock, world):
    base.open()
    base.arm()
    drive(base, clock, 0.5, 0.0, 1.0)
    base.stop()
    clock.sleep(0.1)
    assert not base.status().moving
    x = world.robot.get()[0]
    base.command_velocity(0.5, 0.0)
    base.disarm()
    clock.sleep(1.0)
    assert world.robot.get()[0] == x and not base.status().armed
    with pytest.raises(DriverStateError):
        base.command_velocity(0.5, 0.0)


def test_estop_halts_at_once_disarms_and_refuses_arming_until_released(base, clock, world):
    base.open()
    base.arm()
    base.command_velocity(0.5, 0.0)
    clock.sleep(0.5)
    base.estop()
    x = world.robot.get()[0]
    clock.sleep(1.0)
    st = base.status()
    assert world.robot.get()[0] == x and st.estop and not st.armed and not st.moving
    with pytest.raises(DeviceReportedError, match="E-stop"):
        base.arm()
    base.estop(False)
    base.arm()
    base.command_velocity(0.1, 0.0)


def test_motor_fault_is_reported_and_stops_motion(base, clock, world):
    base.open()
    base.arm()
    base.command_velocity(0.5, 0.0)
    clock.sleep(0.2)
    base.set_fault("motor_1", "low_battery")
    st = base.status()
    assert st.error_bits == LIMO_FAULT_BITS["motor_1"] | LIMO_FAULT_BITS["low_battery"]
    assert st.faults == ("low_battery", "motor_1") and not st.moving
    with pytest.raises(DeviceReportedError, match="motor_1"):
        base.command_velocity(0.5, 0.0)
    base.set_fault()
    assert base.status().faults == ()
    base.command_velocity(0.5, 0.0)


def test_low_battery_alone_is_reported_but_does_not_stop_motion(base, clock):
    base.open()
    base.arm()
    base.set_fault("low_battery")
    base.set_battery(10.4)
    base.command_velocity(0.2, 0.0)
    clock.sleep(0.1)
    st = base.status()
    assert st.moving and st.battery_v == 10.4 and st.faults == ("low_battery",)


def test_fault_names_decode_unknown_bits_and_reject_unknown_names(base):
    assert fault_names(0x0401) == ("low_battery", "bit_0x0400")
    base.open()
    with pytest.raises(ValueError, match="unknown fault"):
        base.set_fault("flat_tyre")


def test_command_watchdog_stops_a_base_that_hears_nothing(world, clock):
    with SimBase(world, clock, command_timeout_s=0.5) as b:
        b.arm()
        b.command_velocity(0.5, 0.0)
        clock.sleep(0.4)
        assert b.status().moving
        clock.sleep(0.2)
        assert not b.status().moving


def test_non_finite_command_is_rejected(base):
    base.open()
    base.arm()
    with pytest.raises(ValueError, match="non-finite"):
        base.command_velocity(math.nan, 0.0)


def test_base_close_stops_detaches_and_is_idempotent(base, clock, world):
    base.open()
    base.arm()
    base.command_velocity(0.5, 0.0)
    clock.sleep(0.2)
    base.close()
    x = world.robot.get()[0]
    clock.sleep(1.0)
    assert world.robot.get()[0] == x
    base.close()
    for call in (base.status, base.arm, base.stop, base.open):
        with pytest.raises(DriverStateError):
            call()


# --- gas sensor


def make_sensor(world, clock, **kw) -> SimGasSensor:
    kw.setdefault("sigma_env", 1e-9)
    kw.setdefault("beta", 0.0)
    return SimGasSensor(world, clock, rng=np.random.default_rng(1), **kw)


def test_sensor_reads_background_plus_the_plume_at_the_robot(world, clock):
    world.robot.set(4.0, 5.0, 0.0)
    with make_sensor(world, clock) as s:
        assert isinstance(s, GasSensor)
        r = s.read(5.0)
    c = world.concentration_mg_m3(4.0, 5.0)
    assert c > 10.0
    assert isinstance(r, GasSample)
    assert r.co2_ppm == pytest.approx(420.0 + mg_m3_to_ppm(c, 22.0), rel=1e-9)
    assert r.temperature_c == 22.0 and 0 <= r.humidity_rh <= 100


def test_sensor_samples_every_interval_and_read_waits_for_a_fresh_one(world, clock):
    with make_sensor(world, clock, interval_s=2.0) as s:
        stamps = [s.read(5.0).stamp_s for _ in range(3)]
        assert stamps == pytest.approx([2.0, 4.0, 6.0])
        clock.sleep(0.5)
        r = s.read(5.0)                    # not the 6.0 sample: it was taken before the call
        assert r.stamp_s == pytest.approx(8.0) and clock.now() == pytest.approx(8.0)


def test_sensor_read_with_a_timeout_shorter_than_the_interval_times_out(world, clock):
    with make_sensor(world, clock, interval_s=2.0) as s:
        with pytest.raises(DeviceTimeoutError, match="no new sample within 0.5 s"):
            s.read(0.5)
        assert clock.now() == pytest.approx(0.5)


def test_sensor_noise_follows_the_sensor_model(world, clock):
    world.robot.set(4.0, 5.0, 0.0)
    c = world.concentration_mg_m3(4.0, 5.0)
    with SimGasSensor(world, clock, sigma_env=30.0, beta=0.25, rng=np.random.default_rng(5),
                      interval_s=2.0) as s:
        z = np.array([s.read(3.0).co2_ppm for _ in range(400)])
    expected_std_ppm = mg_m3_to_ppm(math.sqrt((0.25 * c) ** 2 + 30.0**2), 22.0)
    assert z.mean() == pytest.approx(420.0 + mg_m3_to_ppm(c, 22.0), abs=3 * expected_std_ppm / 20)
    assert z.std() == pytest.approx(expected_std_ppm, rel=0.15)


def test_sensor_clips_the_excess_at_zero_when_asked(world, clock):
    world.robot.set(0.0, 9.0, 0.0)   # far upwind: C is about zero
    with SimGasSensor(world, clock, sigma_env=30.0, beta=0.0, rng=np.random.default_rng(2),
                      clip_at_zero=True) as s:
        z = np.array([s.read(3.0).co2_ppm for _ in range(50)])
    assert z.min() == 420.0 and (z > 420.0).any()


def test_sensor_readings_are_reproducible_from_the_rng_seed(world, clock):
    def run():
        clk = SimClock()
        with SimGasSensor(world, clk, sigma_env=30.0, beta=0.25, rng=np.random.default_rng(9)) as s:
            return [s.read(3.0).co2_ppm for _ in range(5)]

    assert run() == run()


def test_first_order_response_lags_a_step_in_concentration(world, clock):
    world.robot.set(0.0, 9.0, 0.0)
    target = 420.0 + mg_m3_to_ppm(world.concentration_mg_m3(4.0, 5.0), 22.0)
    with make_sensor(world, clock, tau63_s=20.0) as s:
        s.read(3.0)
        world.robot.set(4.0, 5.0, 0.0)
        first = s.read(3.0).co2_ppm
        for _ in range(10):            # 20 s = one tau63
            r = s.read(3.0)
        for _ in range(40):
            late = s.read(3.0)
    assert first < 420.0 + 0.2 * (target - 420.0)
    assert r.co2_ppm == pytest.approx(420.0 + (1 - math.exp(-1)) * (target - 420.0), rel=0.02)
    assert late.co2_ppm == pytest.approx(target, rel=0.01)


def test_sensor_faults_raise_the_matching_errors(world, clock):
    with make_sensor(world, clock) as s:
        s.faults.nan = True
        with pytest.raises(InvalidReadingError, match="nan"):
            s.read(3.0)
        s.faults.nan, s.faults.error = False, True
        with pytest.raises(DeviceReportedError):
            s.read(3.0)
        s.faults.error, s.faults.timeout = False, True
        t0 = clock.now()
        with pytest.raises(DeviceTimeoutError):
            s.read(5.0)
        assert clock.now() - t0 == pytest.approx(5.0)
        s.faults.timeout = False
        assert math.isfinite(s.read(3.0).co2_ppm)


def test_sensor_close_is_idempotent_and_read_after_close_is_refused(world, clock):
    s = make_sensor(world, clock)
    with pytest.raises(DriverStateError, match="before open"):
        s.read(1.0)
    s.open()
    s.close()
    s.close()
    with pytest.raises(DriverStateError, match="after close"):
        s.read(1.0)


# --- pose source


def test_pose_source_takes_a_pose_at_open_and_then_at_its_rate(world, clock):
    with SimPoseSource(world, clock, rate_hz=10.0) as p:
        assert isinstance(p, PoseSource)
        first = p.latest()
        assert (first.stamp_s, first.x_m, first.y_m) == (0.0, 1.0, 1.0)
        world.robot.set(2.0, 3.0, 0.5)
        clock.sleep(0.35)
        q = p.latest()
        assert q.stamp_s == pytest.approx(0.3) and (q.x_m, q.y_m, q.yaw_rad) == (2.0, 3.0, 0.5)
        assert p.age_s() == pytest.approx(0.05)


def test_pose_source_follows_the_driven_base(world, clock):
    with SimBase(world, clock) as b, SimPoseSource(world, clock) as p:
        b.arm()
        drive(b, clock, 0.5, 0.0, 2.0)
        assert p.latest().x_m == pytest.approx(2.0, abs=0.06)


def test_pose_source_noise_has_the_requested_std(world, clock):
    with SimPoseSource(world, clock, noise_std_m=0.05, rate_hz=100.0, rng=np.random.default_rng(4)) as p:
        xs = []
        for _ in range(500):
            clock.sleep(0.01)
            xs.append(p.latest().x_m)
    assert np.std(xs) == pytest.approx(0.05, rel=0.15)
    assert np.mean(xs) == pytest.approx(1.0, abs=0.01)


def test_stale_fault_freezes_the_stamp_and_the_age_grows(world, clock):
    with SimPoseSource(world, clock, stale_after_s=0.5) as p:
        clock.sleep(0.2)
        p.faults.stale = True
        stamp = p.latest().stamp_s
        clock.sleep(1.0)
        assert p.latest().stamp_s == stamp and p.age_s() == pytest.approx(1.0) and p.is_stale()
        p.faults.stale = False
        clock.sleep(0.1)
        assert not p.is_stale()


def test_freeze_fault_keeps_fresh_stamps_on_a_stuck_pose(world, clock):
    with SimPoseSource(world, clock) as p:
        p.faults.freeze = True
        world.robot.set(3.0, 3.0, 0.0)
        clock.sleep(0.5)
        q = p.latest()
        assert q.stamp_s == pytest.approx(0.5) and (q.x_m, q.y_m) == (1.0, 1.0) and not p.is_stale()


def test_jump_fault_offsets_the_pose(world, clock):
    with SimPoseSource(world, clock) as p:
        p.faults.jump_x_m, p.faults.jump_yaw_rad = 1.5, 4.0
        clock.sleep(0.1)
        q = p.latest()
        assert q.x_m == pytest.approx(2.5) and q.yaw_rad == pytest.approx(4.0 - 2 * math.pi)


def test_pose_source_with_stale_fault_cannot_open(world, clock):
    p = SimPoseSource(world, clock)
    p.faults.stale = True
    with pytest.raises(DeviceTimeoutError):
        p.open()
    p.faults.stale = False
    p.open()
    p.close()


def test_pose_source_close_is_idempotent_and_use_after_close_is_refused(world, clock):
    p = SimPoseSource(world, clock)
    with pytest.raises(DriverStateError, match="before open"):
        p.latest()
    p.open()
    p.close()
    p.close()
    for call in (p.latest, p.age_s, p.open):
        with pytest.raises(DriverStateError):
            call()


def test_driving_toward_the_source_raises_the_co2_reading(world, clock):
    world.robot.set(1.0, 5.0, 0.0)
    with SimBase(world, clock) as b, make_sensor(world, clock) as s:
        b.arm()
        low = s.read(3.0).co2_ppm
        drive(b, clock, 0.5, 0.0, 6.0)       # 3 m toward the source at (5, 5)
        b.stop()
        high = s.read(3.0).co2_ppm
    assert high > low + 10.0


def test_sim_pose_source_reports_a_foreign_publisher_fault_and_keeps_it(world, clock):
    src = SimPoseSource(world, clock)
    src.open()
    try:
        assert src.fault() is None
        src.faults.foreign_publisher = True
        assert src.fault().startswith("pose_publisher_conflict:")
        src.faults.foreign_publisher = False
        assert src.fault() is not None
    finally:
        src.close()
