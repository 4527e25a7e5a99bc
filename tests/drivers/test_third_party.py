"""Our codecs, drivers and emulators against implementations we did not write (the dev extra): minimalmodbus and
pymodbus as Modbus masters against the SCD30 emulator, our SCD30Sensor against a pymodbus-served SCD30 register
map, rosbags as the CDR serializer of nav_msgs/msg/Odometry, and property tests (hypothesis) of every parser."""

from __future__ import annotations

import asyncio
import math
import struct
import threading
import time
import warnings

import numpy as np
import pytest
import serial

from drivers.errors import DriverError, FrameError
from drivers.limo import protocol as limo
from drivers.scd30 import SCD30Sensor
from drivers.scd30 import protocol as mb
from drivers.zenoh_pose import OdometryMsg, decode_odometry, encode_odometry
from sim.clock import SimClock
from sim.ptylink import NullModem
from sim.scd30_emulator import SCD30Emulator

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


class Level:
    def __init__(self, ppm: float):
        self.ppm = ppm

    def __call__(self) -> float:
        return self.ppm


@pytest.fixture
def emu():
    e = SCD30Emulator(Level(612.5), tau63_s=1e-3, repeatability_ppm=0.0, continuous=True, speedup=20.0)
    e.start()
    yield e
    e.stop()


# ------------------------------------------------------------------------------------------------ minimalmodbus

@pytest.fixture
def instrument(emu):
    minimalmodbus = pytest.importorskip("minimalmodbus")
    ser = serial.serial_for_url(emu.port, baudrate=mb.BAUDRATE, timeout=0.3)
    inst = minimalmodbus.Instrument(ser, mb.SLAVE_ADDRESS, mode=minimalmodbus.MODE_RTU)
    inst.clear_buffers_before_each_transaction = True
    yield inst
    ser.close()


def test_minimalmodbus_reads_firmware_data_ready_and_the_three_floats_from_the_emulator(instrument, emu):
    import minimalmodbus
    assert instrument.read_register(mb.REG_FIRMWARE_VERSION, functioncode=3) == 0x0342
    deadline = time.monotonic() + 2.0
    while instrument.read_register(mb.REG_DATA_READY, functioncode=3) != 1:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    floats = [instrument.read_float(mb.REG_READ_MEASUREMENT + i, functioncode=3, number_of_registers=2,
                                    byteorder=minimalmodbus.BYTEORDER_BIG) for i in (0, 2, 4)]
    assert floats == [pytest.approx(612.5, abs=1e-3), pytest.approx(25.0), pytest.approx(45.0)]
    regs = instrument.read_registers(mb.REG_READ_MEASUREMENT, 6, functioncode=3)     # one 6-register read
    assert mb.decode_measurement(struct.pack(">6H", *regs)) == tuple(floats)


def test_minimalmodbus_writes_the_interval_with_function_6_and_reads_it_back(instrument, emu):
    instrument.write_register(mb.REG_MEASUREMENT_INTERVAL, 5, functioncode=6)
    assert instrument.read_register(mb.REG_MEASUREMENT_INTERVAL, functioncode=3) == 5
    assert emu.interval_s == 5


def test_minimalmodbus_sees_the_emulators_exceptions(instrument):
    import minimalmodbus
    with pytest.raises(minimalmodbus.IllegalRequestError):          # exception 02
        instrument.read_register(0x0050, functioncode=3)
    with pytest.raises(minimalmodbus.IllegalRequestError):          # exception 03
        instrument.write_register(mb.REG_MEASUREMENT_INTERVAL, 1, functioncode=6)
    with pytest.raises(minimalmodbus.IllegalRequestError):          # FC 16 (minimalmodbus' default): exception 01
        instrument.write_register(mb.REG_MEASUREMENT_INTERVAL, 5)


# ------------------------------------------------------------------------------------------------ pymodbus

def _pymodbus():
    pytest.importorskip("pymodbus")
    from pymodbus.client import ModbusSerialClient
    return ModbusSerialClient


def _unit_kw(method) -> str:
    import inspect
    params = inspect.signature(method).parameters
    return "device_id" if "device_id" in params else "slave"


def test_pymodbus_client_reads_and_decodes_the_floats_from_the_emulator(emu):
    client_cls = _pymodbus()
    client = client_cls(emu.port, baudrate=mb.BAUDRATE, timeout=0.5, retries=0)
    assert client.connect()
    try:
        kw = {_unit_kw(client.read_holding_registers): mb.SLAVE_ADDRESS}
        fw = client.read_holding_registers(mb.REG_FIRMWARE_VERSION, count=1, **kw)
        assert not fw.isError() and fw.registers == [0x0342]
        time.sleep(0.2)
        rr = client.read_holding_registers(mb.REG_READ_MEASUREMENT, count=6, **kw)
        assert not rr.isError()
        vals = [client.convert_from_registers(rr.registers[i:i + 2], client.DATATYPE.FLOAT32) for i in (0, 2, 4)]
        assert vals == [pytest.approx(612.5, abs=1e-3), pytest.approx(25.0), pytest.approx(45.0)]
        wr = client.write_register(mb.REG_MEASUREMENT_INTERVAL, 7, **kw)
        assert not wr.isError() and emu.interval_s == 7
        bad = client.read_holding_registers(0x0050, count=1, **kw)
        assert bad.isError() and bad.exception_code == mb.EXC_ILLEGAL_DATA_ADDRESS
    finally:
        client.close()


class PymodbusSCD30:
    """A pymodbus RTU server on one end of a null-modem pty pair, serving the SCD30's register map (floats
    encoded by pymodbus itself); our driver opens the other end."""

    def __init__(self, co2: float, t: float, rh: float):
        client_cls = _pymodbus()
        from pymodbus.datastore import ModbusServerContext, ModbusSparseDataBlock
        try:
            from pymodbus.datastore import ModbusDeviceContext as DeviceContext
            ctx_kw = "devices"
        except ImportError:                                   # pymodbus < 3.10 (the newest on Python 3.8: 3.6)
            from pymodbus.datastore import ModbusSlaveContext as DeviceContext
            ctx_kw = "slaves"
        regs = []
        for v in (co2, t, rh):
            regs += client_cls.convert_to_registers(v, client_cls.DATATYPE.FLOAT32)
        values = {mb.REG_FIRMWARE_VERSION: 0x0342, mb.REG_MEASUREMENT_INTERVAL: 2, mb.REG_DATA_READY: 1,
                  mb.REG_START_CONTINUOUS: 0, mb.REG_STOP_CONTINUOUS: 0}
        values.update({mb.REG_READ_MEASUREMENT + i: r for i, r in enumerate(regs)})
        self.block = ModbusSparseDataBlock(values)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.context = ModbusServerContext(**{ctx_kw: {mb.SLAVE_ADDRESS: DeviceContext(hr=self.block)}},
                                               single=False)
        self.modem = NullModem()
        self.port = self.modem.port_b
        self._loop = asyncio.new_event_loop()
        self._server = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fieldste-pymodbus", daemon=True)
        self._thread.start()
        assert self._ready.wait(5.0), "pymodbus server did not start"

    def _run(self) -> None:
        from pymodbus.server import ModbusSerialServer

        async def main():
            self._server = ModbusSerialServer(self.context, port=self.modem.port_a, baudrate=mb.BAUDRATE)
            self._loop.call_later(0.2, self._ready.set)
            await self._server.serve_forever()

        self._loop.run_until_complete(main())

    def close(self) -> None:
        if self._server is not None:
            asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(5.0)
        self._thread.join(5.0)
        self._loop.close()
        self.modem.close()


def test_our_driver_reads_a_pymodbus_served_scd30_register_map():
    server = PymodbusSCD30(612.5, 23.5, 41.0)
    try:
        sensor = SCD30Sensor(server.port, clock=SimClock(), response_timeout_s=0.5, open_timeout_s=2.0)
        with sensor:
            assert sensor.firmware_version() == (3, 66)
            s = sensor.read(5.0)
            assert (s.co2_ppm, s.temperature_c, s.humidity_rh) == (612.5, 23.5, 41.0)
            sensor.set_interval(9)
            assert sensor.get_interval() == 9                 # held by pymodbus' datastore
            with pytest.raises(mb.ModbusExceptionError, match="illegal data address"):
                sensor.get_asc()                      # not in the served map: pymodbus answers exception 02
    finally:
        server.close()


# ------------------------------------------------------------------------------------------------ rosbags

def _rosbags_odometry(ts, msg: OdometryMsg):
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quat, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    PoseCov, Vec3 = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/Vector3"]
    Twist, TwistCov = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistWithCovariance"]
    return T["nav_msgs/msg/Odometry"](
        header=Header(stamp=Time(sec=msg.stamp_sec, nanosec=msg.stamp_nanosec), frame_id=msg.frame_id),
        child_frame_id=msg.child_frame_id,
        pose=PoseCov(pose=Pose(position=Point(x=msg.x_m, y=msg.y_m, z=msg.z_m),
                               orientation=Quat(x=msg.qx, y=msg.qy, z=msg.qz, w=msg.qw)),
                     covariance=np.array(msg.pose_covariance, dtype=np.float64)),
        twist=TwistCov(twist=Twist(linear=Vec3(*msg.twist_linear_mps), angular=Vec3(*msg.twist_angular_radps)),
                       covariance=np.array(msg.twist_covariance, dtype=np.float64)))


@pytest.fixture(scope="module")
def typestore():
    pytest.importorskip("rosbags")
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_HUMBLE)


_frame_ids = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FF), min_size=0, max_size=13)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frame_id=_frame_ids, child=_frame_ids, yaw=st.floats(-math.pi, math.pi),
       xyz=st.tuples(*[st.floats(-1e4, 1e4)] * 3), sec=st.integers(0, 2 ** 31 - 1),
       nsec=st.integers(0, 999_999_999), big_endian=st.booleans(),
       cov=st.lists(st.floats(-1e3, 1e3), min_size=36, max_size=36))
def test_cdr_codec_is_byte_exact_against_rosbags(typestore, frame_id, child, yaw, xyz, sec, nsec, big_endian, cov):
    qz, qw = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    msg = OdometryMsg(sec, nsec, frame_id, child, *xyz, 0.0, 0.0, qz, qw, pose_covariance=tuple(cov),
                      twist_linear_mps=(0.1, -0.2, 0.0), twist_angular_radps=(0.0, 0.0, 0.3),
                      twist_covariance=tuple(reversed(cov)))
    ref = bytes(typestore.serialize_cdr(_rosbags_odometry(typestore, msg), "nav_msgs/msg/Odometry",
                                        little_endian=not big_endian))
    assert encode_odometry(msg, big_endian=big_endian) == ref       # our encoder = rosbags' serializer
    got = decode_odometry(ref)                                       # our decoder reads rosbags' bytes
    assert (got.frame_id, got.child_frame_id, got.stamp_sec, got.stamp_nanosec) == (frame_id, child, sec, nsec)
    assert (got.x_m, got.y_m, got.z_m, got.qz, got.qw) == (*xyz, qz, qw)
    assert got.pose_covariance == tuple(cov)
    back = typestore.deserialize_cdr(encode_odometry(msg, big_endian=big_endian), "nav_msgs/msg/Odometry")
    assert back.header.frame_id == frame_id and back.child_frame_id == child


# ------------------------------------------------------------------------------------------------ property tests

def _vendor_parse(stream: bytes):
    """The vendor C++ ``processRxData`` state machine (hardware-protocols.md 1.3), as a reference: wait for 0x55,
    require 0x0E (else restart), id, 8 data bytes, count, checksum; a bad checksum drops the frame, no re-scan."""
    out, state, buf = [], 0, bytearray()
    for b in stream:
        if state == 0:
            if b == 0x55:
                buf, state = bytearray((b,)), 1
        elif state == 1:
            if b == 0x0E:
                buf.append(b)
                state = 2
            else:
                state = 0
        else:
            buf.append(b)
            if len(buf) == 14:
                state = 0
                if sum(buf[4:12]) & 0xFF == buf[13]:
                    out.append(limo.Frame((buf[2] << 8) | buf[3], bytes(buf[4:12]), buf[12]))
    return out


_limo_frames = st.one_of(
    st.builds(lambda v, w: limo.encode_motion_state(limo.MotionState(v, w, 0.0, 0.0)),
              st.floats(-3, 3), st.floats(-10, 10)),
    st.builds(lambda a, b: limo.encode_odometry(limo.Odometry(a, b)), st.integers(-2 ** 31, 2 ** 31 - 1),
              st.integers(-2 ** 31, 2 ** 31 - 1)),
    st.builds(lambda v, c, bat, err, mm: limo.encode_system_state(limo.SystemState(v, c, bat, err, mm)),
              st.integers(0, 2), st.integers(0, 2), st.floats(0, 30), st.integers(0, 0x03FF),
              st.sampled_from(limo.MOTION_MODES)),
    st.builds(lambda y, p_, r: limo.encode_imu_euler(limo.ImuEuler(y, p_, r)), st.floats(-180, 180),
              st.floats(-90, 90), st.floats(-180, 180)),
    st.builds(lambda i, d: limo.encode_frame(i, d), st.sampled_from(limo.ID_ACTUATOR_HS + limo.ID_ACTUATOR_LS),
              st.binary(min_size=8, max_size=8)),
)


@settings(max_examples=200, deadline=None)
@given(frames=st.lists(_limo_frames, max_size=30), cuts=st.lists(st.integers(0, 500), max_size=10))
def test_limo_parser_matches_the_vendor_parser_on_valid_streams_however_they_are_split(frames, cuts):
    stream = b"".join(frames)
    parser = limo.FrameParser()
    got, last = [], 0
    for c in sorted(set(min(c, len(stream)) for c in cuts)) + [len(stream)]:
        got += parser.feed(stream[last:c])
        last = c
    assert got == _vendor_parse(stream)
    assert len(got) == len(frames) and parser.garbage_bytes == 0


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400), frames=st.lists(_limo_frames, max_size=5), flips=st.lists(
    st.tuples(st.integers(0, 10_000), st.integers(0, 7)), max_size=8))
def test_limo_parser_never_raises_on_random_and_mutated_bytes_and_accounts_for_every_byte(data, frames, flips):
    stream = bytearray(data + b"".join(frames))
    for pos, bit in flips:
        if stream:
            stream[pos % len(stream)] ^= 1 << bit
    parser = limo.FrameParser()
    out = parser.feed(bytes(stream))
    assert len(stream) == 14 * parser.frames_ok + parser.garbage_bytes + parser.pending_bytes
    for f in out:
        assert limo.implausible_reason(f) is None
        limo.decode_message(f)                         # every accepted frame decodes


@settings(max_examples=300, deadline=None)
@given(reply=st.binary(max_size=40), count=st.integers(1, 8), mutate=st.booleans())
def test_modbus_reply_parsers_raise_only_driver_errors(reply, count, mutate):
    if mutate:
        reply = mb.append_crc(reply[:2 * count + 3])     # a CRC-valid frame of arbitrary content
    for call in (lambda: mb.decode_read_response(reply, count),
                 lambda: mb.check_write_echo(mb.encode_write_request(mb.REG_MEASUREMENT_INTERVAL, 2), reply)):
        try:
            call()
        except DriverError:
            pass


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=800), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)),
                                                    max_size=6), cut=st.integers(0, 800))
def test_cdr_decoder_raises_only_frame_errors_on_random_and_mutated_payloads(data, flips, cut):
    good = bytearray(encode_odometry(OdometryMsg.planar(12.5, 1.0, 2.0, 0.3)))
    for pos, bit in flips:
        good[pos % len(good)] ^= 1 << bit
    for payload in (data, bytes(good), bytes(good[:cut])):
        try:
            decode_odometry(payload)
        except FrameError:
            pass
