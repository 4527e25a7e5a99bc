"""The per-role conformance checks: they pass on the simulated drivers and on ZenohPoseSource over loopback
Zenoh (and on a real FAST-LIO2 bridge with ``--hw-zenoh tcp/IP:7447``), and they catch drivers that
break the contract."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drivers.conformance import check_base, check_gas_sensor, check_pose_source
from drivers.interfaces import GasSample, MonotonicClock, Pose2D
from drivers.zenoh_pose import FrameTransform, ZenohPoseSource
from drivers.zenoh_session import ZenohSessionConfig, free_tcp_port, loopback_pair
from fieldste.scenarios import Scenario
from sim.clock import SimClock
from sim.pose_publisher import PosePublisher
from sim.sim_drivers import SimBase, SimGasSensor, SimPoseSource
from sim.world import PlumeWorld, RobotState

SCENARIO = Scenario(source_xy_m=(5.0, 5.0), start_xy_m=(2.0, 3.0), q_mg_s=200.0, tau_s=100.0, D_m2_s=0.2,
                    V_m_s=0.1, chi_deg=90.0, seed=11)


@pytest.fixture
def world():
    return PlumeWorld(SCENARIO)


@pytest.fixture
def clock():
    return SimClock(start_s=100.0)


# --- the simulated drivers pass


@pytest.mark.parametrize("kwargs", [{}, {"max_linear_accel_mps2": 0.5, "command_timeout_s": 0.3}])
def test_sim_base_passes_check_base_and_barely_moves(world, clock, kwargs):
    base = SimBase(world, clock, **kwargs)
    check_base(base, clock)
    x, y, _ = world.robot.get()
    assert 0.0 < abs(x - 2.0) <= 0.02 and y == pytest.approx(3.0)


def test_sim_gas_sensor_passes_check_gas_sensor(world, clock):
    check_gas_sensor(SimGasSensor(world, clock, sigma_env=30.0, beta=0.25, rng=np.random.default_rng(0)), clock)


def test_sim_pose_source_passes_check_pose_source(world, clock):
    check_pose_source(SimPoseSource(world, clock, noise_std_m=0.01), clock)


# --- the Zenoh pose source passes, on the emulator and (with --hw-zenoh) on a real bridge


@pytest.fixture(params=["emulator", pytest.param("hardware", marks=pytest.mark.hardware)])
def zenoh_pose_source(request):
    if request.param == "hardware":
        endpoint = request.config.getoption("--hw-zenoh")
        if not endpoint:
            pytest.skip("needs --hw-zenoh ENDPOINT (a zenoh-bridge-ros2dds next to FAST-LIO2)")
        yield ZenohPoseSource(ZenohSessionConfig(connect=(endpoint,)), liveliness_key=None, open_timeout_s=10.0)
        return
    pub_cfg, sub_cfg = loopback_pair(free_tcp_port())
    tf = FrameTransform(1.0, -1.0, 0.3)
    with PosePublisher(pub_cfg, RobotState(2.0, 3.0, 0.5), rate_hz=20.0, transform=tf):
        yield ZenohPoseSource(sub_cfg, transform=tf, open_timeout_s=3.0)


def test_zenoh_pose_source_passes_check_pose_source(zenoh_pose_source):
    check_pose_source(zenoh_pose_source, MonotonicClock())


# --- the checks catch contract violations (and close the driver anyway)


class BaseMovingBeforeArm(SimBase):
    def command_velocity(self, linear_mps: float, angular_radps: float) -> None:
        self._require_open("command_velocity()")
        self._cmd = (linear_mps, angular_radps)   # no arm check


class BaseCloseNotIdempotent(SimBase):
    def close(self) -> None:
        if self._phase == "closed":
            raise RuntimeError("already closed")
        super().close()


class SensorReturningCachedSamples(SimGasSensor):
    def read(self, timeout_s: float) -> GasSample:
        if self._sample is None:
            return super().read(timeout_s)
        return self._sample


class SensorReturningATuple(SimGasSensor):
    def read(self, timeout_s: float):
        s = super().read(timeout_s)
        return (s.stamp_s, s.co2_ppm)


class PoseOnWallClock(SimPoseSource):
    def latest(self) -> Pose2D:
        return dataclasses.replace(super().latest(), stamp_s=1.7e9)


def test_check_base_catches_motion_before_arm(world, clock):
    base = BaseMovingBeforeArm(world, clock)
    with pytest.raises(AssertionError, match=r"command_velocity\(\) before arm\(\) must raise DriverStateError"):
        check_base(base, clock)
    assert base._phase == "closed"


def test_check_base_catches_a_close_that_is_not_idempotent(world, clock):
    with pytest.raises(AssertionError, match="idempotent"):
        check_base(BaseCloseNotIdempotent(world, clock), clock)


def test_check_base_refuses_to_move_a_robot_more_than_a_few_centimetres(world, clock):
    with pytest.raises(ValueError, match="exceeds"):
        check_base(SimBase(world, clock), clock, speed_mps=0.5, move_s=1.0)
    assert world.robot.get()[:2] == (2.0, 3.0)


def test_check_gas_sensor_catches_cached_readings(world, clock):
    sensor = SensorReturningCachedSamples(world, clock, sigma_env=30.0, beta=0.25)
    with pytest.raises(AssertionError, match="cached"):
        check_gas_sensor(sensor, clock)
    assert sensor._phase == "closed"


def test_check_gas_sensor_catches_the_wrong_return_type(world, clock):
    with pytest.raises(AssertionError, match="must return GasSample"):
        check_gas_sensor(SensorReturningATuple(world, clock, sigma_env=30.0, beta=0.25), clock)


def test_check_pose_source_catches_stamps_off_the_driver_clock(world, clock):
    with pytest.raises(AssertionError, match="not on the driver clock"):
        check_pose_source(PoseOnWallClock(world, clock), clock)


def test_check_pose_source_catches_a_source_that_never_updates(world, clock):
    with pytest.raises(AssertionError, match="no newer pose within 2.0 s"):
        check_pose_source(SimPoseSource(world, clock, rate_hz=0.1), clock)


def test_check_pose_source_catches_an_object_that_is_no_pose_source(clock):
    with pytest.raises(AssertionError, match="does not implement PoseSource"):
        check_pose_source(object(), clock)  # type: ignore[arg-type]
