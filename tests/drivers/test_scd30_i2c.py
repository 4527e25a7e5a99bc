"""SCD30 over I2C: the CRC-8 codecs against Sensirion's documented values, and SCD30I2cSensor (Sensirion's own
sensirion-i2c-scd30 / sensirion-i2c-driver stack) against the transceiver-level emulator."""

from __future__ import annotations

import math

import pytest

from drivers.conformance import check_gas_sensor
from drivers.errors import (
    ChecksumError,
    ConnectionLostError,
    DeviceTimeoutError,
    DriverStateError,
    FrameError,
    InvalidReadingError,
)
from drivers.interfaces import GasSensor
from drivers.scd30 import i2c_protocol as i2c
from drivers.scd30.i2c_driver import SCD30I2cSensor
from sim.clock import SimClock
from sim.scd30_emulator import SCD30Emulator, SCD30Faults
from sim.scd30_i2c_emulator import SCD30I2cEmulator

pytest.importorskip("sensirion_i2c_scd30")


class Level:
    def __init__(self, ppm: float):
        self.ppm = ppm

    def __call__(self) -> float:
        return self.ppm


def make(ppm: float = 800.0, faults=None, interval_s: int = 2, **kw):
    clock = SimClock()
    model = SCD30Emulator(Level(ppm), clock=clock, tau63_s=1e-3, repeatability_ppm=0.0, faults=faults,
                          interval_s=interval_s)
    bus = SCD30I2cEmulator(model)
    kw.setdefault("open_timeout_s", 1.0)
    sensor = SCD30I2cSensor("/dev/i2c-emulated", clock=clock, transceiver=bus, **kw)
    return sensor, bus, model, clock


# ------------------------------------------------------------------------------------------------ codecs

def test_crc8_of_beef_is_0x92_as_documented():
    assert i2c.crc8(b"\xbe\xef") == 0x92


def test_setting_the_interval_to_120_s_writes_the_documented_bytes():
    assert i2c.encode_command(i2c.CMD_MEASUREMENT_INTERVAL, 120) == bytes.fromhex("46 00 00 78 C0")


def test_measurement_is_18_bytes_of_words_with_crc_and_round_trips():
    raw = i2c.encode_measurement(439.09, 27.23, 48.81)
    assert len(raw) == i2c.MEASUREMENT_BYTES
    assert all(raw[i + 2] == i2c.crc8(raw[i:i + 2]) for i in range(0, 18, 3))
    co2, t, rh = i2c.decode_measurement(raw)
    assert (co2, t, rh) == (pytest.approx(439.09, abs=1e-4), pytest.approx(27.23, abs=1e-5),
                            pytest.approx(48.81, abs=1e-5))


def test_a_bad_crc8_names_the_word_and_keeps_the_bytes():
    raw = bytearray(i2c.encode_words([0x0342, 0x0001]))
    raw[5] ^= 0x01
    with pytest.raises(ChecksumError, match="word 1") as ei:
        i2c.decode_words(bytes(raw))
    assert ei.value.data == bytes(raw)


def test_a_read_that_is_not_whole_triples_is_a_frame_error():
    with pytest.raises(FrameError):
        i2c.decode_words(b"\x03\x42")


def test_unknown_commands_and_bad_words_are_refused():
    with pytest.raises(ValueError):
        i2c.encode_command(0x1234)
    with pytest.raises(ValueError):
        i2c.encode_words([True])


# ------------------------------------------------------------------------------------------------ driver

def test_driver_implements_the_gas_sensor_protocol_and_constructs_without_io():
    s = SCD30I2cSensor("/dev/does-not-exist")
    assert isinstance(s, GasSensor) and not s.is_open
    with pytest.raises(DriverStateError):
        s.read(1.0)


def test_open_reads_firmware_sets_interval_and_starts_at_the_given_pressure_through_sensirions_driver():
    sensor, bus, model, _ = make(interval_s=5, pressure_mbar=950)
    with sensor:
        assert sensor.firmware_version() == (3, 66)
        assert model.interval_s == 2 and model.running and model.pressure_mbar == 950
    writes = [tx for _, tx, _ in bus.transfers if tx is not None and len(tx) == 5]
    assert i2c.encode_command(i2c.CMD_MEASUREMENT_INTERVAL, 2) in writes
    assert i2c.encode_command(i2c.CMD_START_CONTINUOUS, 950) in writes
    assert all(addr == 0x61 for addr, _, _ in bus.transfers)


def test_open_leaves_a_matching_interval_unwritten_to_spare_the_nvm():
    sensor, bus, model, _ = make()
    with sensor:
        pass
    assert (0x0025, 2) not in model.writes


def test_reads_are_fresh_samples_and_the_first_after_a_start_is_dropped():
    sensor, bus, model, clock = make(ppm=420.0, faults=SCD30Faults(zero_after_start=True))
    with sensor:
        stamps = []
        for _ in range(3):
            t_call = clock.now()
            s = sensor.read(5.0)
            assert s.co2_ppm == pytest.approx(420.0) and s.stamp_s > t_call
            stamps.append(s.stamp_s)
        assert sensor.samples_discarded == 1
        assert [b - a for a, b in zip(stamps, stamps[1:])] == [pytest.approx(2.0, abs=0.11)] * 2


def test_i2c_sensor_passes_the_gas_sensor_conformance_check():
    sensor, _, _, clock = make()
    check_gas_sensor(sensor, clock)


def test_a_nacked_reply_is_a_device_timeout_naming_the_command_and_the_next_call_works():
    sensor, bus, model, _ = make()
    with sensor:
        model.faults.drop_replies = 1
        with pytest.raises(DeviceTimeoutError, match=r"get data ready \(0x0202\): no acknowledge from address 0x61"):
            sensor.data_ready()
        assert sensor.firmware_version() == (3, 66)


def test_a_corrupted_crc8_is_a_checksum_error_and_the_next_call_works():
    sensor, bus, model, _ = make()
    with sensor:
        model.faults.corrupt_crc_replies = 1
        with pytest.raises(ChecksumError) as ei:
            sensor.firmware_version()
        assert "/dev/i2c-emulated" in str(ei.value)
        assert sensor.firmware_version() == (3, 66)


def test_an_absent_sensor_fails_open_within_the_timeout_on_the_clock():
    sensor, bus, model, clock = make(faults=SCD30Faults(disconnected=True), open_timeout_s=0.5)
    t0 = clock.now()
    with pytest.raises(DeviceTimeoutError, match="did not answer the firmware request within 0.5 s"):
        sensor.open()
    assert clock.now() - t0 == pytest.approx(0.5, abs=0.11)
    assert not sensor.is_open


def test_an_unplugged_bus_is_a_connection_lost_error():
    sensor, bus, _, _ = make()
    with sensor:
        bus.hang_up()
        with pytest.raises(ConnectionLostError, match="/dev/i2c-emulated"):
            sensor.data_ready()


def test_a_missing_bus_device_names_it():
    with pytest.raises(ConnectionLostError, match="/nonexistent/i2c-9"):
        SCD30I2cSensor("/nonexistent/i2c-9").open()


@pytest.mark.parametrize("knob, needle", [("nan_readings", "nan"), ("negative_readings", "-25.0"),
                                          ("out_of_range_readings", "45000.0")])
def test_an_invalid_co2_reading_is_an_invalid_reading_and_the_next_is_valid(knob, needle):
    sensor, _, model, _ = make()
    with sensor:
        sensor.read(5.0)
        setattr(model.faults, knob, 1)
        with pytest.raises(InvalidReadingError, match=needle):
            sensor.read(5.0)
        assert sensor.read(5.0).co2_ppm == pytest.approx(800.0)


def test_an_invalid_temperature_keeps_the_co2_value():
    sensor, _, model, _ = make()
    with sensor:
        sensor.read(5.0)
        model.faults.bad_climate_readings = 1
        s = sensor.read(5.0)
        assert s.co2_ppm == pytest.approx(800.0) and math.isnan(s.temperature_c) and math.isnan(s.humidity_rh)


def test_soft_reset_reboots_and_measurement_resumes():
    # Sensirion's driver sleeps its 2 s post-reset delay in wall time; on the emulator's clock the sensor boots
    # for 1.5 s, and the driver retries the firmware request (NACKed while booting) within open_timeout_s
    sensor, _, model, _ = make(faults=SCD30Faults(zero_after_start=True), open_timeout_s=2.0)
    with sensor:
        sensor.read(5.0)
        sensor.soft_reset()
        assert sensor.read(10.0).co2_ppm == pytest.approx(800.0)
        assert sensor.samples_discarded == 2


def test_emulator_nacks_another_address_an_unknown_command_and_a_bad_argument_crc():
    _, bus, model, _ = make()
    assert bus.transceive(0x62, b"\xd1\x00", 3, 0.0, 0.0)[0] == 2
    assert bus.transceive(0x61, b"\x12\x34", 3, 0.0, 0.0)[0] == 2
    bad = bytearray(i2c.encode_command(i2c.CMD_MEASUREMENT_INTERVAL, 5))
    bad[-1] ^= 0xFF
    assert bus.transceive(0x61, bytes(bad), None, 0.0, 0.0)[0] == 2
    assert model.interval_s == 2
    status, _, rx = bus.transceive(0x61, b"\xd1\x00", 3, 0.0, 0.0)
    assert status == 0 and i2c.decode_words(rx) == (0x0342,)


def test_make_scd30_builds_the_driver_of_the_bus_and_says_which():
    from drivers.scd30 import SCD30Sensor, make_scd30
    drv, text = make_scd30("i2c", "/dev/i2c-1", interval_s=4)
    assert isinstance(drv, SCD30I2cSensor) and drv.device == "/dev/i2c-1" and drv.interval_s == 4
    assert "bus i2c" in text and "/dev/i2c-1" in text
    drv, text = make_scd30("modbus", "/dev/scd30", retries=0)
    assert isinstance(drv, SCD30Sensor) and drv.retries == 0 and "bus modbus" in text
    with pytest.raises(ValueError, match="'can'"):
        make_scd30("can", "/dev/x")


@pytest.mark.hardware
def test_gas_sensor_conformance_on_a_real_i2c_scd30(request):
    from drivers.interfaces import MonotonicClock
    bus = request.config.getoption("--hw-scd30-i2c")
    if not bus:
        pytest.skip("needs --hw-scd30-i2c /dev/i2c-N")
    clock = MonotonicClock()
    check_gas_sensor(SCD30I2cSensor(bus, clock=clock, open_timeout_s=5.0), clock, read_timeout_s=10.0)
