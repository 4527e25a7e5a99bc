"""SCD30 driver against the SCD30 emulator over a real pty (and a real sensor with --hw-scd30 PORT -m hardware).

Most tests share one :class:`sim.clock.SimClock` between driver and emulator: the bytes cross a real pty in real
time while measurement intervals and the first-order response run in simulated time, so they are exact and fast.
"""

from __future__ import annotations

import math
import threading
import time
from typing import NamedTuple

import numpy as np
import pytest
import serial

from drivers.errors import (
    ChecksumError,
    ConnectionLostError,
    DeviceTimeoutError,
    DriverStateError,
    FrameError,
    InvalidReadingError,
)
from drivers.interfaces import GasSample, GasSensor, MonotonicClock
from drivers.scd30 import SCD30Sensor
from drivers.scd30 import protocol as p
from fieldste.scenarios import Scenario
from sim.clock import SimClock
from sim.ptylink import PtyLink
from sim.scd30_emulator import THREAD_NAME, SCD30Emulator, SCD30Faults, plume_co2_source
from sim.world import PlumeWorld

pytestmark = pytest.mark.timeout(30)


class Level:
    """A CO2 source the test sets by hand (ppm)."""

    def __init__(self, ppm: float):
        self.ppm = float(ppm)

    def __call__(self) -> float:
        return self.ppm


class Rig(NamedTuple):
    emu: SCD30Emulator
    sensor: SCD30Sensor
    source: Level
    clock: SimClock


@pytest.fixture
def clock():
    return SimClock()


@pytest.fixture
def emulators():
    made = []

    def make(source, **kw) -> SCD30Emulator:
        emu = SCD30Emulator(source, **kw)
        emu.start()
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()


@pytest.fixture
def sensors():
    made = []

    def make(url, **kw) -> SCD30Sensor:
        s = SCD30Sensor(url, **kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def make_rig(clock, emulators, sensors, ppm=800.0, emu_kw=None, **sensor_kw) -> Rig:
    source = Level(ppm)
    ekw = dict(clock=clock, tau63_s=1e-3, repeatability_ppm=0.0)
    ekw.update(emu_kw or {})
    emu = emulators(source, **ekw)
    skw = dict(clock=clock, response_timeout_s=0.1, open_timeout_s=1.0, retries=0)
    skw.update(sensor_kw)
    sensor = sensors(emu.port, **skw)
    sensor.open()
    return Rig(emu, sensor, source, clock)


@pytest.fixture
def rig(clock, emulators, sensors) -> Rig:
    """An opened driver on an emulator at 800 ppm that responds at once (tau63 1 ms), no noise, no retries."""
    return make_rig(clock, emulators, sensors)


def raw_exchange(port: str, frame: bytes, n: int, timeout_s: float = 0.2) -> bytes:
    with serial.serial_for_url(port, baudrate=p.BAUDRATE, timeout=timeout_s) as ser:
        ser.write(frame)
        return ser.read(n)


# ------------------------------------------------------------------------------------------------ lifecycle

def test_driver_implements_the_gas_sensor_protocol_and_constructs_without_io():
    s = SCD30Sensor("/dev/does-not-exist-scd30")
    assert isinstance(s, GasSensor)
    assert not s.is_open


def test_open_reads_firmware_sets_interval_and_starts_continuous_measurement(clock, emulators, sensors):
    emu = emulators(Level(600.0), clock=clock, interval_s=5)   # NVM holds another interval, not measuring
    s = sensors(emu.port, clock=clock, interval_s=2)
    s.open()
    assert s.firmware_version() == (3, 66)
    assert s.get_interval() == 2 and emu.interval_s == 2
    assert emu.running
    assert (p.REG_MEASUREMENT_INTERVAL, 2) in emu.writes and (p.REG_START_CONTINUOUS, 0) in emu.writes


def test_open_leaves_a_matching_interval_unwritten_to_spare_the_nvm(clock, emulators, sensors):
    emu = emulators(Level(600.0), clock=clock, interval_s=2)
    sensors(emu.port, clock=clock, interval_s=2).open()
    assert [w for w in emu.writes if w[0] == p.REG_MEASUREMENT_INTERVAL] == []


def test_open_starts_measurement_with_the_given_ambient_pressure(clock, emulators, sensors):
    emu = emulators(Level(600.0), clock=clock)
    sensors(emu.port, clock=clock, pressure_mbar=1013).open()
    assert emu.pressure_mbar == 1013 and (p.REG_START_CONTINUOUS, 1013) in emu.writes


def test_open_with_no_device_raises_device_timeout_naming_the_port_fast():
    link = PtyLink()   # a port with nothing behind it
    try:
        s = SCD30Sensor(link.port, response_timeout_s=0.05, open_timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError) as ei:
            s.open()
        assert time.monotonic() - t0 < 1.0
        msg = str(ei.value)
        assert link.port in msg and "61 03 00 20 00 01 8C 60" in msg and "0.3 s" in msg
        assert not s.is_open
    finally:
        link.close()


def test_open_of_a_missing_port_raises_connection_lost():
    s = SCD30Sensor("/dev/does-not-exist-scd30")
    with pytest.raises(ConnectionLostError, match="does-not-exist-scd30"):
        s.open()


def test_close_twice_is_harmless_and_use_after_close_is_a_state_error(rig):
    rig.sensor.close()
    rig.sensor.close()
    with pytest.raises(DriverStateError):
        rig.sensor.read(1.0)
    with pytest.raises(DriverStateError):
        rig.sensor.firmware_version()


def test_read_before_open_is_a_state_error():
    with pytest.raises(DriverStateError):
        SCD30Sensor("/dev/does-not-exist-scd30").read(1.0)


def test_close_leaves_continuous_measurement_running_as_the_nvm_would(rig):
    rig.sensor.close()
    assert rig.emu.running
    assert [w for w in rig.emu.writes if w[0] == p.REG_STOP_CONTINUOUS] == []


def test_context_manager_opens_and_closes(clock, emulators):
    emu = emulators(Level(600.0), clock=clock)
    with SCD30Sensor(emu.port, clock=clock) as s:
        assert s.is_open and s.firmware_version() == (3, 66)
    assert not s.is_open


def test_constructor_rejects_settings_outside_the_sensor_ranges():
    for kw in (dict(interval_s=1), dict(interval_s=1801), dict(pressure_mbar=500), dict(pressure_mbar=1500),
               dict(retries=-1), dict(response_timeout_s=0.0)):
        with pytest.raises(ValueError):
            SCD30Sensor("/dev/null", **kw)


# ------------------------------------------------------------------------------------------------ reading

def test_read_returns_a_reading_near_the_source_after_the_response_settles(clock, emulators, sensors):
    r = make_rig(clock, emulators, sensors, ppm=420.0, emu_kw=dict(tau63_s=1.0))
    r.source.ppm = 900.0
    for _ in range(6):   # 12 s = 12 tau
        s = r.sensor.read(5.0)
    assert isinstance(s, GasSample)
    assert s.co2_ppm == pytest.approx(900.0, abs=0.01)
    assert s.temperature_c == pytest.approx(25.0) and s.humidity_rh == pytest.approx(45.0)


def test_noisy_readings_average_to_the_source_within_the_repeatability(clock, emulators, sensors):
    r = make_rig(clock, emulators, sensors, ppm=800.0, emu_kw=dict(repeatability_ppm=10.0, seed=3))
    vals = np.array([r.sensor.read(5.0).co2_ppm for _ in range(20)])
    assert abs(vals.mean() - 800.0) < 10.0
    assert 3.0 < vals.std() < 20.0


@pytest.mark.parametrize("interval_s", [2, 5])
def test_after_a_step_the_reading_follows_one_minus_exp_of_minus_t_over_tau(clock, emulators, sensors,
                                                                              interval_s):
    tau = 20.0
    r = make_rig(clock, emulators, sensors, ppm=400.0, emu_kw=dict(tau63_s=tau), interval_s=interval_s,
                 retries=2)                       # not a timeout test: a reply late on a loaded machine is retried
    before = r.sensor.read(3.0 * interval_s)          # two intervals: the first sample after a start is dropped
    assert before.co2_ppm == pytest.approx(400.0, abs=1e-3)
    r.source.ppm = 1400.0   # the step, between two samples
    prev_stamp = before.stamp_s
    for n in range(1, 16):
        s = r.sensor.read(10.0)
        expected = 400.0 + 1000.0 * (1.0 - math.exp(-n * interval_s / tau))
        assert s.co2_ppm == pytest.approx(expected, abs=2e-3), n
        assert s.stamp_s - prev_stamp == pytest.approx(interval_s, abs=r.sensor.poll_s + 1e-6)
        prev_stamp = s.stamp_s


def test_read_discards_a_sample_measured_before_the_call(rig):
    rig.clock.sleep(2.5)                 # the t=2 s sample is taken at 800 ppm and left unread
    assert rig.sensor.data_ready()
    rig.source.ppm = 500.0
    t_call = rig.clock.now()
    s = rig.sensor.read(5.0)
    assert s.co2_ppm == pytest.approx(500.0)
    assert s.stamp_s >= 4.0 > t_call


def test_consecutive_reads_are_fresh_samples_never_a_cached_value(rig):
    stamps = [rig.sensor.read(5.0).stamp_s for _ in range(3)]
    assert all(b - a == pytest.approx(2.0, abs=0.11) for a, b in zip(stamps, stamps[1:]))
    assert rig.emu.samples_taken == 4 and rig.sensor.samples_discarded == 1   # the first after the start


def test_read_times_out_on_the_clock_when_measurement_is_stopped(rig):
    rig.sensor.stop_continuous()
    assert not rig.emu.running
    t0 = rig.clock.now()
    with pytest.raises(DeviceTimeoutError, match="no new measurement within 3 s") as ei:
        rig.sensor.read(3.0)
    assert rig.emu.port in str(ei.value)
    assert rig.clock.now() - t0 == pytest.approx(3.0, abs=1e-6)
    rig.sensor.start_continuous(0)
    assert rig.sensor.read(5.0).co2_ppm == pytest.approx(800.0)


def test_read_in_real_time_on_a_monotonic_clock(emulators, sensors):
    clk = MonotonicClock()
    emu = emulators(Level(700.0), clock=clk, tau63_s=1e-3, repeatability_ppm=0.0, speedup=20.0)  # 0.1 s
    s = sensors(emu.port, clock=clk, poll_s=0.01)
    s.open()
    t0 = time.monotonic()
    a, b = s.read(1.0), s.read(1.0)
    assert time.monotonic() - t0 < 1.0     # each read waits at most two 0.1 s periods
    assert a.co2_ppm == pytest.approx(700.0) and b.stamp_s > a.stamp_s > t0


# ------------------------------------------------------------------------------------------------ commands

def test_interval_is_written_and_read_back(rig):
    rig.sensor.set_interval(10)
    assert rig.sensor.get_interval() == 10 and rig.emu.interval_s == 10
    with pytest.raises(ValueError):
        rig.sensor.set_interval(1)


def test_asc_is_switched_and_read_back(rig):
    rig.sensor.set_asc(True)
    assert rig.sensor.get_asc() and rig.emu.asc_enabled
    rig.sensor.set_asc(False)
    assert not rig.sensor.get_asc()


def test_forced_recalibration_shifts_readings_to_the_reference(rig):
    rig.source.ppm = 600.0
    rig.sensor.read(5.0)
    rig.sensor.forced_recalibration(400)
    assert rig.sensor.read(5.0).co2_ppm == pytest.approx(400.0, abs=1e-3)
    with pytest.raises(ValueError):
        rig.sensor.forced_recalibration(300)


def test_temperature_offset_and_altitude_round_trip(rig):
    rig.sensor.set_temperature_offset(1.5)
    rig.sensor.set_altitude(350)
    assert rig.sensor.get_temperature_offset() == pytest.approx(1.5)
    assert rig.sensor.get_altitude() == 350
    assert rig.sensor.read(5.0).temperature_c == pytest.approx(23.5, abs=1e-4)


def test_start_continuous_rejects_a_pressure_outside_700_to_1400_mbar(rig):
    with pytest.raises(ValueError):
        rig.sensor.start_continuous(1500)


def test_soft_reset_waits_for_the_reboot_and_measurement_resumes(rig):
    t0 = rig.clock.now()
    rig.sensor.soft_reset()
    assert rig.clock.now() - t0 >= rig.sensor.boot_s
    assert rig.sensor.firmware_version() == (3, 66)
    assert rig.emu.running
    assert rig.sensor.read(5.0).co2_ppm == pytest.approx(800.0)


# ------------------------------------------------------------------------------------------------ faults

def test_dropped_reply_raises_device_timeout_naming_the_request_and_the_next_call_works(rig):
    rig.emu.faults.drop_replies = 1
    with pytest.raises(DeviceTimeoutError) as ei:
        rig.sensor.firmware_version()
    msg = str(ei.value)
    assert rig.emu.port in msg and "61 03 00 20 00 01 8C 60" in msg and "attempt 1 of 1" in msg
    assert rig.sensor.firmware_version() == (3, 66)


def test_dropped_replies_within_the_retries_are_recovered(clock, emulators, sensors):
    r = make_rig(clock, emulators, sensors, retries=2)
    r.emu.faults.drop_replies = 2
    assert r.sensor.firmware_version() == (3, 66)
    assert r.emu.faults.drop_replies == 0


def test_timeouts_beyond_the_last_retry_propagate(clock, emulators, sensors):
    r = make_rig(clock, emulators, sensors, retries=2)
    r.emu.faults.drop_replies = 3
    with pytest.raises(DeviceTimeoutError, match="attempt 3 of 3"):
        r.sensor.get_interval()
    assert r.sensor.get_interval() == 2


def test_corrupted_crc_raises_checksum_error_with_the_bytes_and_the_driver_stays_usable(rig):
    rig.emu.faults.corrupt_crc_replies = 1
    good = p.encode_read_response(p.encode_registers([0x0342]))
    with pytest.raises(ChecksumError) as ei:
        rig.sensor.firmware_version()
    msg = str(ei.value)
    assert rig.emu.port in msg and "61 03 02 03 42" in msg
    assert f"expected {good[-2]:02X} {good[-1]:02X}" in msg
    assert f"received {good[-2] ^ 0xFF:02X} {good[-1] ^ 0xFF:02X}" in msg
    assert rig.sensor.firmware_version() == (3, 66)


def test_checksum_errors_are_not_retried(clock, emulators, sensors):
    r = make_rig(clock, emulators, sensors, retries=3)
    r.emu.faults.corrupt_crc_replies = 1
    with pytest.raises(ChecksumError):
        r.sensor.data_ready()


def test_garbage_before_a_reply_is_a_frame_error_and_the_next_call_works(rig):
    rig.emu.faults.garbage_replies = 1
    with pytest.raises(FrameError) as ei:
        rig.sensor.get_interval()
    msg = str(ei.value)
    assert "00 FF A5 5A 61 03 02 00 02" in msg and "expected the slave address 0x61" in msg
    assert rig.sensor.get_interval() == 2


def test_a_slow_reply_within_the_response_timeout_is_accepted(rig):
    rig.emu.faults.delay_s = 0.03
    assert rig.sensor.firmware_version() == (3, 66)


def test_a_reply_later_than_the_timeout_is_a_timeout_and_is_flushed_before_the_next_request(rig):
    rig.emu.faults.delay_s = 0.25
    with pytest.raises(DeviceTimeoutError):
        rig.sensor.firmware_version()
    rig.emu.faults.delay_s = 0.0
    time.sleep(0.35)    # the late firmware reply (03 42) is now waiting in the port's input buffer
    assert rig.sensor.get_interval() == 2


@pytest.mark.parametrize("knob,needle,raw", [
    ("nan_readings", "nan", "7F C0 00 00"),
    ("negative_readings", "-25.0", "C1 C8 00 00"),
    ("out_of_range_readings", "45000.0", "47 2F C8 00"),
])
def test_invalid_reading_raises_with_the_value_and_raw_bytes_and_the_next_read_is_valid(rig, knob, needle, raw):
    rig.sensor.read(5.0)                 # past the sample dropped after the start
    setattr(rig.emu.faults, knob, 1)
    with pytest.raises(InvalidReadingError) as ei:
        rig.sensor.read(5.0)
    msg = str(ei.value)
    assert needle in msg and raw in msg and rig.emu.port in msg
    assert rig.sensor.read(5.0).co2_ppm == pytest.approx(800.0)


def test_a_disconnected_sensor_times_out_and_a_reconnected_one_answers(rig):
    rig.emu.faults.disconnected = True
    with pytest.raises(DeviceTimeoutError):
        rig.sensor.data_ready()
    rig.emu.faults.disconnected = False
    assert rig.sensor.firmware_version() == (3, 66)


def test_a_vanished_port_raises_connection_lost_naming_the_port(rig):
    rig.emu.hang_up()
    with pytest.raises(ConnectionLostError) as ei:
        rig.sensor.firmware_version()
    assert rig.emu.port in str(ei.value)
    rig.sensor.close()


# ------------------------------------------------------------------------------------------------ emulator

@pytest.fixture
def emu(clock, emulators) -> SCD30Emulator:
    return emulators(Level(600.0), clock=clock)


def test_emulator_runs_one_named_thread_that_stop_joins(clock):
    def running():
        return [t for t in threading.enumerate() if t.name == THREAD_NAME and t.is_alive()]

    assert THREAD_NAME == "fieldste-scd30-emu"
    e = SCD30Emulator(Level(600.0), clock=clock)
    with e:
        assert len(running()) == 1
    assert running() == []
    e.stop()


def test_emulator_echoes_a_write_byte_for_byte(emu):
    frame = bytes.fromhex("61 06 00 25 00 02 10 60")
    assert raw_exchange(emu.port, frame, 8) == frame


def test_emulator_answers_the_golden_firmware_and_measurement_requests(emu):
    fw = raw_exchange(emu.port, bytes.fromhex("61 03 00 20 00 01 8C 60"), 7)
    assert p.decode_registers(p.decode_read_response(fw, 1)) == (0x0342,)
    meas = raw_exchange(emu.port, bytes.fromhex("61 03 00 28 00 06 4C 60"), 17)
    assert len(meas) == 17 and p.frame_crc_ok(meas) and meas[:3] == bytes.fromhex("61 03 0C")


def test_emulator_answers_an_unknown_register_with_exception_02(emu):
    reply = raw_exchange(emu.port, p.encode_read_request(0x0050, 1), 5)
    assert reply == p.encode_exception_response(0x03, 0x02)
    with pytest.raises(p.ModbusExceptionError, match="illegal data address"):
        p.decode_read_response(reply, 1)


def test_emulator_answers_a_write_to_a_read_only_register_with_exception_02(emu):
    reply = raw_exchange(emu.port, p.encode_write_request(p.REG_FIRMWARE_VERSION, 1), 5)
    assert reply == p.encode_exception_response(0x06, 0x02)


def test_emulator_answers_an_out_of_range_value_with_exception_03(emu):
    reply = raw_exchange(emu.port, p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, 1), 5)
    assert reply == p.encode_exception_response(0x06, 0x03)
    assert emu.interval_s == 2


def test_emulator_answers_an_unsupported_function_with_exception_01(emu):
    reply = raw_exchange(emu.port, p.append_crc(bytes.fromhex("61 05 00 00 FF 00")), 5)
    assert reply == p.encode_exception_response(0x05, 0x01)


def test_emulator_stays_silent_on_a_bad_crc_and_answers_the_next_good_request(emu):
    bad = bytearray(bytes.fromhex("61 03 00 20 00 01 8C 60"))
    bad[-1] ^= 0x55
    assert raw_exchange(emu.port, bytes(bad), 7, timeout_s=0.1) == b""
    assert emu.bad_crc_requests == 1
    good = raw_exchange(emu.port, bytes.fromhex("61 03 00 20 00 01 8C 60"), 7)
    assert p.decode_read_response(good, 1) == bytes.fromhex("03 42")


def test_emulator_ignores_requests_for_another_slave(emu):
    assert raw_exchange(emu.port, p.encode_read_request(0x20, 1, slave=0x62), 7, timeout_s=0.1) == b""


def test_emulator_measures_only_while_continuous_measurement_runs(clock):
    e = SCD30Emulator(Level(600.0), clock=clock, repeatability_ppm=0.0)   # not started: model only
    clock.sleep(10.0)
    e.advance()
    assert e.samples_taken == 0 and not e.data_ready
    assert e.handle_frame(p.encode_write_request(p.REG_START_CONTINUOUS, 0)) is not None
    clock.sleep(4.5)
    e.advance()
    assert e.samples_taken == 2 and e.data_ready
    e.handle_frame(p.encode_write_request(p.REG_STOP_CONTINUOUS, 1))
    clock.sleep(10.0)
    e.advance()
    assert e.samples_taken == 2


def test_emulator_clears_data_ready_when_the_measurement_is_read(clock):
    e = SCD30Emulator(Level(600.0), clock=clock, continuous=True, repeatability_ppm=0.0)
    clock.sleep(2.0)
    ready = e.handle_frame(p.encode_read_request(p.REG_DATA_READY, 1))
    assert p.decode_registers(p.decode_read_response(ready, 1)) == (1,)
    meas = e.handle_frame(p.encode_read_request(p.REG_READ_MEASUREMENT, 6))
    assert p.decode_measurement(p.decode_read_response(meas, 6))[0] == pytest.approx(600.0)
    assert not e.data_ready


def test_faults_default_to_none():
    f = SCD30Faults()
    assert (f.drop_replies, f.corrupt_crc_replies, f.garbage_replies, f.delay_s, f.nan_readings,
            f.negative_readings, f.out_of_range_readings, f.disconnected) == (0, 0, 0, 0.0, 0, 0, 0, False)


# ------------------------------------------------------------------------------------------------ plume source

def _world() -> PlumeWorld:
    sc = Scenario(source_xy_m=(2.0, 4.0), start_xy_m=(5.0, 4.0), q_mg_s=200.0, tau_s=100.0, D_m2_s=0.2,
                  V_m_s=0.3, chi_deg=90.0, seed=7)
    return PlumeWorld(sc, background_ppm=420.0)


def test_plume_source_is_the_world_concentration_at_the_robot_in_ppm():
    world = _world()
    src = plume_co2_source(world, sigma_env=0.0, beta=0.0, rng=np.random.default_rng(0))
    x, y, _ = world.robot.get()
    c = world.concentration_mg_m3(x, y)
    assert c > 0
    assert src() == pytest.approx(world.co2_ppm_at(x, y, c))
    world.robot.set(2.5, 4.0, 0.0)
    assert src() == pytest.approx(world.co2_ppm_at(2.5, 4.0, world.concentration_mg_m3(2.5, 4.0)))


def test_plume_source_draws_noise_from_the_shared_sensor_model():
    from fieldste.sensor import sample_measurement
    world = _world()
    src = plume_co2_source(world, sigma_env=30.0, beta=0.25, rng=np.random.default_rng(11), clip_at_zero=True)
    x, y, _ = world.robot.get()
    c = world.concentration_mg_m3(x, y)
    z = sample_measurement(c, 30.0, 0.25, np.random.default_rng(11), True)
    assert src() == pytest.approx(world.co2_ppm_at(x, y, float(z)))


def test_emulator_fed_by_the_plume_settles_on_the_plume_value(clock, emulators, sensors):
    world = _world()
    src = plume_co2_source(world, sigma_env=0.0, beta=0.0, rng=np.random.default_rng(0))
    emu = emulators(src, clock=clock, tau63_s=2.0, repeatability_ppm=0.0)
    s = sensors(emu.port, clock=clock)
    s.open()
    world.robot.set(3.0, 4.0, 0.0)
    for _ in range(10):
        reading = s.read(5.0)
    assert reading.co2_ppm == pytest.approx(src(), rel=1e-4)


# ------------------------------------------------------------------------------------------------ hardware rerun

@pytest.fixture(params=["emulator", pytest.param("hardware", marks=pytest.mark.hardware)])
def any_scd30(request, clock, emulators):
    """An unopened driver and its clock: on the emulator always, on a real SCD30 with --hw-scd30 PORT."""
    if request.param == "hardware":
        url = request.config.getoption("--hw-scd30")
        if not url:
            pytest.skip("needs --hw-scd30 PORT")
        clk = MonotonicClock()
        return SCD30Sensor(url, clock=clk), clk, 6.0
    emu = emulators(Level(600.0), clock=clock, seed=1)
    return SCD30Sensor(emu.port, clock=clock), clock, 5.0


def test_firmware_read_and_close_on_any_scd30(any_scd30):
    sensor, clk, timeout_s = any_scd30
    try:
        sensor.open()
        major, minor = sensor.firmware_version()
        assert 1 <= major <= 255 and 0 <= minor <= 255
        t_call = clk.now()
        s = sensor.read(timeout_s)
        assert s.stamp_s > t_call
        assert 0.0 <= s.co2_ppm <= 40000.0 and -40.0 <= s.temperature_c <= 70.0 and 0 <= s.humidity_rh <= 100
    finally:
        sensor.close()
    sensor.close()
    with pytest.raises(DriverStateError):
        sensor.read(1.0)


def test_gas_sensor_conformance_on_any_scd30(any_scd30):
    conformance = pytest.importorskip("drivers.conformance")
    sensor, clk, timeout_s = any_scd30
    conformance.check_gas_sensor(sensor, clk, read_timeout_s=timeout_s)


# ------------------------------------------------------------------------------------------------ first reading

def test_the_first_sample_after_a_start_is_dropped_so_a_zero_ppm_start_reading_never_arrives(clock, emulators,
                                                                                              sensors):
    r = make_rig(clock, emulators, sensors, ppm=420.0, emu_kw=dict(faults=SCD30Faults(zero_after_start=True)))
    samples = [r.sensor.read(5.0) for _ in range(3)]
    assert [s.co2_ppm for s in samples] == [pytest.approx(420.0)] * 3
    assert r.sensor.samples_discarded == 1
    r.sensor.soft_reset()                # a restart: the 0 ppm reading again, dropped again
    assert r.sensor.read(10.0).co2_ppm == pytest.approx(420.0)
    assert r.sensor.samples_discarded == 2


def test_an_exact_zero_ppm_reading_is_invalid_whenever_it_comes(rig):
    rig.sensor.read(5.0)
    rig.source.ppm = 0.0
    with pytest.raises(InvalidReadingError, match="exactly 0.0 ppm"):
        for _ in range(3):
            rig.sensor.read(5.0)


def test_an_out_of_range_temperature_keeps_the_co2_value(rig):
    rig.sensor.read(5.0)
    rig.emu.faults.bad_climate_readings = 1
    s = rig.sensor.read(5.0)
    assert s.co2_ppm == pytest.approx(800.0)
    assert math.isnan(s.temperature_c) and math.isnan(s.humidity_rh)
    s = rig.sensor.read(5.0)
    assert s.temperature_c == pytest.approx(25.0) and s.humidity_rh == pytest.approx(45.0)


def test_a_second_open_of_the_same_port_is_refused_while_in_use(rig, sensors):
    other = sensors(rig.emu.port, clock=rig.clock, open_timeout_s=0.2)
    with pytest.raises(ConnectionLostError, match="another process holds it"):
        other.open()
    assert rig.sensor.firmware_version() == (3, 66)


def test_emulator_answers_an_11_byte_function_16_write_with_exception_01(emu):
    req = p.append_crc(bytes.fromhex("61 10 00 25 00 01 02 00 05"))
    assert len(req) == 11
    reply = raw_exchange(emu.port, req, 5)
    assert reply == p.encode_exception_response(0x10, 0x01)
    with pytest.raises(p.ModbusExceptionError, match="illegal function"):
        p.decode_read_response(reply, 1, function_code=0x10)
    assert emu.interval_s == 2
