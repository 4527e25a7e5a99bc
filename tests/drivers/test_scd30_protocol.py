"""SCD30 Modbus RTU codecs against the golden frames of hardware-protocols.md section 2.3."""

from __future__ import annotations

import math
import random
import struct

import pytest

from drivers.errors import ChecksumError, DeviceReportedError, FrameError, InvalidReadingError
from drivers.scd30 import protocol as p


def reference_crc16_modbus(data: bytes) -> int:
    """Bitwise from the spec: init 0xFFFF; per byte XOR into the low byte, then 8 times shift right and XOR
    0xA001 whenever the bit shifted out is 1."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            lsb = crc & 1
            crc >>= 1
            if lsb:
                crc ^= 0xA001
    return crc


def h(text: str) -> bytes:
    return bytes.fromhex(text)


GOLDEN_REQUESTS = [
    ("soft reset", p.encode_write_request(p.REG_SOFT_RESET, 1), "61 06 00 34 00 01 00 64"),
    ("firmware", p.encode_read_request(p.REG_FIRMWARE_VERSION, 1), "61 03 00 20 00 01 8C 60"),
    ("read measurement", p.encode_read_request(p.REG_READ_MEASUREMENT, 6), "61 03 00 28 00 06 4C 60"),
    ("data ready", p.encode_read_request(p.REG_DATA_READY, 1), "61 03 00 27 00 01 3D A1"),
    ("start, no pressure", p.encode_write_request(p.REG_START_CONTINUOUS, 0), "61 06 00 36 00 00 60 64"),
    ("start 1013 mbar", p.encode_write_request(p.REG_START_CONTINUOUS, 1013), "61 06 00 36 03 F5 A0 D3"),
    ("stop", p.encode_write_request(p.REG_STOP_CONTINUOUS, 1), "61 06 00 37 00 01 F0 64"),
    ("interval 2 s", p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, 2), "61 06 00 25 00 02 10 60"),
    ("ASC off", p.encode_write_request(p.REG_ASC, 0), "61 06 00 3A 00 00 A0 67"),
    ("ASC on", p.encode_write_request(p.REG_ASC, 1), "61 06 00 3A 00 01 61 A7"),
    ("FRC 400 ppm", p.encode_write_request(p.REG_FORCED_RECALIBRATION, 400), "61 06 00 39 01 90 51 9B"),
]
GOLDEN_MEASUREMENT_REPLY = h("61 03 0C 43 DB 8C 2E 41 D9 E7 FF 42 43 3A 1B 50 07")


# ------------------------------------------------------------------------------------------------------ CRC

def test_crc16_modbus_check_value_of_123456789_is_4b37():
    assert p.crc16_modbus(b"123456789") == 0x4B37


def test_crc16_modbus_of_nothing_is_the_initial_value():
    assert p.crc16_modbus(b"") == 0xFFFF


def test_crc16_modbus_equals_a_bitwise_reference_on_random_data():
    rnd = random.Random(1234)
    for _ in range(500):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 64)))
        assert p.crc16_modbus(data) == reference_crc16_modbus(data), data.hex()


def test_register_constants_match_the_reference_table():
    assert (p.REG_START_CONTINUOUS, p.REG_STOP_CONTINUOUS, p.REG_MEASUREMENT_INTERVAL, p.REG_DATA_READY,
            p.REG_READ_MEASUREMENT, p.REG_ASC, p.REG_FORCED_RECALIBRATION, p.REG_TEMPERATURE_OFFSET,
            p.REG_ALTITUDE, p.REG_FIRMWARE_VERSION, p.REG_SOFT_RESET) == (
        0x0036, 0x0037, 0x0025, 0x0027, 0x0028, 0x003A, 0x0039, 0x003B, 0x0038, 0x0020, 0x0034)
    assert p.MEASUREMENT_REGISTERS == 6 and p.SLAVE_ADDRESS == 0x61 and p.BAUDRATE == 19200


@pytest.mark.parametrize("name,frame,golden", GOLDEN_REQUESTS, ids=[g[0] for g in GOLDEN_REQUESTS])
def test_request_encoder_reproduces_golden_frame(name, frame, golden):
    assert frame == h(golden)
    assert p.frame_crc_ok(frame)


@pytest.mark.parametrize("name,frame,golden", GOLDEN_REQUESTS, ids=[g[0] for g in GOLDEN_REQUESTS])
def test_golden_frame_crc_is_sent_low_byte_first(name, frame, golden):
    g = h(golden)
    crc = p.crc16_modbus(g[:6])
    assert g[6] == crc & 0xFF and g[7] == crc >> 8


@pytest.mark.parametrize("name,frame,golden", GOLDEN_REQUESTS, ids=[g[0] for g in GOLDEN_REQUESTS])
def test_slave_decodes_golden_request(name, frame, golden):
    req = p.decode_request(h(golden))
    assert req is not None
    assert req.raw == h(golden) and req.slave == 0x61
    assert req.function_code in (0x03, 0x06)
    if req.function_code == p.FC_READ_HOLDING:
        rebuilt = p.encode_read_request(req.register, req.value)
    else:
        rebuilt = p.encode_write_request(req.register, req.value)
    assert rebuilt == h(golden)


def test_slave_ignores_a_request_with_a_bad_crc():
    bad = bytearray(h("61 03 00 20 00 01 8C 60"))
    bad[-1] ^= 0x01
    assert p.decode_request(bytes(bad)) is None
    assert p.decode_request(h("61 03 00 20 00 01 8C")) is None


# ------------------------------------------------------------------------------------------------ measurement

def test_golden_measurement_reply_decodes_to_the_datasheet_values():
    data = p.decode_read_response(GOLDEN_MEASUREMENT_REPLY, 6)
    assert data == h("43 DB 8C 2E 41 D9 E7 FF 42 43 3A 1B")
    co2, t, rh = p.decode_measurement(data)
    assert co2 == pytest.approx(439.095, abs=5e-4)
    assert t == pytest.approx(27.24, abs=5e-3)
    assert rh == pytest.approx(48.81, abs=5e-3)


def test_400_ppm_is_0x43c80000():
    assert p.decode_measurement(h("43 C8 00 00") + bytes(8))[0] == 400.0


def test_slave_encoder_reproduces_the_golden_measurement_reply():
    co2, t, rh = p.decode_measurement(GOLDEN_MEASUREMENT_REPLY[3:15])
    assert p.encode_read_response(p.encode_measurement(co2, t, rh)) == GOLDEN_MEASUREMENT_REPLY


def test_decode_measurement_rejects_a_wrong_length():
    with pytest.raises(ValueError, match="12 bytes"):
        p.decode_measurement(bytes(11))


@pytest.mark.parametrize("co2,t,rh,needle", [
    (math.nan, 25.0, 50.0, "nan"),
    (math.inf, 25.0, 50.0, "inf"),
    (-1.0, 25.0, 50.0, "-1.0"),
    (40000.5, 25.0, 50.0, "40000.5"),
    (0.0, 25.0, 50.0, "exactly 0.0 ppm"),
    (-0.0, 25.0, 50.0, "exactly 0.0 ppm"),
])
def test_check_measurement_rejects_invalid_co2_naming_value_and_raw_bytes(co2, t, rh, needle):
    raw = p.encode_measurement(co2, t, rh)
    with pytest.raises(InvalidReadingError) as ei:
        p.check_measurement(co2, t, rh, raw, port="/dev/x")
    msg = str(ei.value)
    assert needle in msg and "/dev/x" in msg
    assert " ".join(f"{b:02X}" for b in raw) in msg
    assert ei.value.data == raw


@pytest.mark.parametrize("t,rh,want", [
    (-41.0, 50.0, (math.nan, 50.0)),
    (71.0, 50.0, (math.nan, 50.0)),
    (25.0, -0.5, (25.0, math.nan)),
    (25.0, 100.5, (25.0, math.nan)),
    (math.nan, math.inf, (math.nan, math.nan)),
])
def test_an_invalid_temperature_or_humidity_keeps_the_co2_and_comes_back_as_nan(t, rh, want):
    got = p.check_measurement(400.0, t, rh, p.encode_measurement(400.0, t, rh))
    assert [math.isnan(g) for g in got] == [math.isnan(w) for w in want]
    assert [g for g in got if not math.isnan(g)] == [w for w in want if not math.isnan(w)]


def test_check_measurement_accepts_the_range_limits():
    for vals in ((0.001, -40.0, 0.0), (40000.0, 70.0, 100.0)):
        assert p.check_measurement(*vals, raw=p.encode_measurement(*vals)) == vals[1:]


def test_firmware_word_splits_into_major_and_minor():
    assert p.decode_firmware(0x0342) == (3, 66)


# ------------------------------------------------------------------------------------------------ replies

def test_read_reply_with_a_bad_crc_raises_checksum_error_with_hex_bytes():
    bad = bytearray(GOLDEN_MEASUREMENT_REPLY)
    bad[-2] ^= 0xFF
    with pytest.raises(ChecksumError) as ei:
        p.decode_read_response(bytes(bad), 6, port="/dev/pts/9")
    msg = str(ei.value)
    assert "/dev/pts/9" in msg
    assert "61 03 0C 43 DB 8C 2E" in msg
    assert "expected 50 07" in msg and "received AF 07" in msg


def test_read_reply_from_another_slave_is_a_frame_error():
    frame = p.encode_read_response(bytes(2), slave=0x62)
    with pytest.raises(FrameError, match="0x62, expected 0x61"):
        p.decode_read_response(frame, 1)


def test_read_reply_with_another_function_code_is_a_frame_error():
    frame = p.encode_read_response(bytes(2), function_code=0x04)
    with pytest.raises(FrameError, match="function code 0x04, expected 0x03"):
        p.decode_read_response(frame, 1)


def test_read_reply_with_a_wrong_byte_count_is_a_frame_error():
    frame = p.append_crc(h("61 03 04 00 00"))  # 7 bytes, as for 1 register, but claims 4 data bytes
    with pytest.raises(FrameError, match="byte count 4, expected 2"):
        p.decode_read_response(frame, 1)


def test_read_reply_of_the_wrong_length_is_a_frame_error():
    with pytest.raises(FrameError, match="9 bytes, expected 7"):
        p.decode_read_response(p.encode_read_response(bytes(4)), 1)


@pytest.mark.parametrize("code,meaning", [(0x01, "illegal function"), (0x02, "illegal data address"),
                                          (0x03, "illegal data value"), (0x04, "slave device failure"),
                                          (0x06, "slave device busy")])
def test_exception_reply_raises_device_reported_error_with_its_meaning(code, meaning):
    frame = p.encode_exception_response(0x03, code)
    assert frame[:3] == bytes((0x61, 0x83, code)) and len(frame) == 5
    with pytest.raises(DeviceReportedError) as ei:
        p.decode_read_response(frame, 6, port="/dev/scd30")
    assert isinstance(ei.value, p.ModbusExceptionError)
    assert ei.value.code == code and ei.value.function_code == 0x03
    assert meaning in str(ei.value) and f"0x{code:02X}" in str(ei.value) and "/dev/scd30" in str(ei.value)


def test_exception_reply_to_a_write_raises_device_reported_error():
    req = p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, 2)
    with pytest.raises(p.ModbusExceptionError, match="illegal data value"):
        p.check_write_echo(req, p.encode_exception_response(0x06, 0x03))


def test_write_echo_must_be_byte_identical():
    req = h("61 06 00 25 00 02 10 60")
    p.check_write_echo(req, req)
    other = p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, 3)
    with pytest.raises(FrameError) as ei:
        p.check_write_echo(req, other, port="/dev/scd30")
    msg = str(ei.value)
    assert "sent 61 06 00 25 00 02 10 60" in msg and "received 61 06 00 25 00 03" in msg


def test_write_echo_with_bad_crc_is_a_checksum_error():
    req = h("61 06 00 25 00 02 10 60")
    with pytest.raises(ChecksumError):
        p.check_write_echo(req, req[:-1] + b"\x61")


def test_write_echo_of_the_wrong_length_is_a_frame_error():
    req = h("61 06 00 25 00 02 10 60")
    with pytest.raises(FrameError, match="7 bytes"):
        p.check_write_echo(req, req[:7])


def test_expected_reply_length_follows_the_request_and_the_exception_flag():
    assert p.expected_reply_length(p.encode_read_request(0x28, 6), h("61 03")) == 17
    assert p.expected_reply_length(p.encode_read_request(0x27, 1), h("61 03")) == 7
    assert p.expected_reply_length(p.encode_write_request(0x25, 2), h("61 06")) == 8
    assert p.expected_reply_length(p.encode_read_request(0x28, 6), h("61 83")) == 5


def test_encoders_reject_values_that_do_not_fit_a_register():
    with pytest.raises(ValueError):
        p.encode_write_request(0x25, 0x10000)
    with pytest.raises(ValueError):
        p.encode_write_request(0x25, -1)
    with pytest.raises(ValueError):
        p.encode_read_request(0x28, 0)
    with pytest.raises(ValueError):
        p.encode_read_request(0x28, 126)


def test_registers_are_big_endian_words():
    assert p.decode_registers(h("00 02 03 42")) == (2, 0x0342)
    assert p.encode_registers([2, 0x0342]) == h("00 02 03 42")
    assert struct.unpack(">f", p.encode_measurement(439.095, 0, 0)[:4])[0] == pytest.approx(439.095)


@pytest.mark.parametrize("value", [True, False, 2.0, 1.5, "1", None])
def test_write_request_refuses_bool_and_float_register_values(value):
    with pytest.raises(ValueError, match="register value"):
        p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, value)


@pytest.mark.parametrize("register", [True, 37.0])
def test_write_and_read_requests_refuse_a_bool_or_float_register_address(register):
    with pytest.raises(ValueError, match="register"):
        p.encode_write_request(register, 2)
    with pytest.raises(ValueError, match="register"):
        p.encode_read_request(register, 1)


def test_a_five_byte_read_reply_with_a_valid_crc_and_the_normal_function_code_is_a_frame_error():
    reply = p.append_crc(bytes((p.SLAVE_ADDRESS, p.FC_READ_HOLDING, 0x02)))
    assert len(reply) == 5 and p.frame_crc_ok(reply)
    with pytest.raises(FrameError) as ei:
        p.decode_read_response(reply, 1)
    assert not isinstance(ei.value, p.ModbusExceptionError)


def test_a_five_byte_write_reply_with_a_valid_crc_and_the_normal_function_code_is_a_frame_error():
    request = p.encode_write_request(p.REG_MEASUREMENT_INTERVAL, 2)
    reply = p.append_crc(bytes((p.SLAVE_ADDRESS, p.FC_WRITE_SINGLE, 0x00)))
    with pytest.raises(FrameError) as ei:
        p.check_write_echo(request, reply)
    assert not isinstance(ei.value, p.ModbusExceptionError)
