"""The hand-written CDR codec for nav_msgs/msg/Odometry, against the layout of reference §3.3."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from drivers.errors import FrameError
from drivers.zenoh_pose import (
    FrameTransform,
    OdometryMsg,
    decode_odometry,
    encode_odometry,
    quaternion_to_yaw,
    yaw_to_quaternion,
)
from sim.pose_publisher import garbage_payloads

GOLDEN_PREFIX = bytes.fromhex("00010000" "00f15365" "15cd5b07" "0c000000") + b"camera_init\x00" \
    + bytes.fromhex("05000000") + b"body\x00" + b"\x00"


def golden_msg(**kw) -> OdometryMsg:
    base = dict(stamp_sec=1_700_000_000, stamp_nanosec=123_456_789, frame_id="camera_init",
                child_frame_id="body", x_m=1.5, y_m=-2.25, z_m=0.125, qx=0.0, qy=0.0, qz=math.sin(0.3),
                qw=math.cos(0.3))
    base.update(kw)
    return OdometryMsg(**base)


def test_encoding_starts_with_the_reference_bytes_and_is_724_bytes_long():
    data = encode_odometry(golden_msg())
    assert len(data) == 724
    assert data[:len(GOLDEN_PREFIX)] == GOLDEN_PREFIX


def test_encoding_places_every_field_at_the_reference_body_offset():
    cov = tuple(float(i) for i in range(36))
    msg = golden_msg(pose_covariance=cov, twist_linear_mps=(0.1, 0.2, 0.3),
                     twist_angular_radps=(0.4, 0.5, 0.6), twist_covariance=tuple(-c for c in cov))
    body = encode_odometry(msg)[4:]
    assert body[33:40] == b"\x00" * 7                     # padding to the 8-byte boundary
    assert struct.unpack_from("<7d", body, 40) == (msg.x_m, msg.y_m, msg.z_m, msg.qx, msg.qy, msg.qz, msg.qw)
    assert struct.unpack_from("<36d", body, 96) == cov
    assert struct.unpack_from("<3d", body, 384) == (0.1, 0.2, 0.3)
    assert struct.unpack_from("<3d", body, 408) == (0.4, 0.5, 0.6)
    assert struct.unpack_from("<36d", body, 432) == tuple(-c for c in cov)
    assert len(body) == 720


def test_big_endian_encoding_has_the_big_endian_header_and_byte_order():
    data = encode_odometry(golden_msg(), big_endian=True)
    assert data[:4] == b"\x00\x00\x00\x00"
    assert struct.unpack_from(">iI", data, 4) == (1_700_000_000, 123_456_789)
    assert struct.unpack_from(">d", data, 4 + 40) == (1.5,)
    assert len(data) == 724


def test_decode_reads_pose_stamp_frames_and_yaw():
    msg = decode_odometry(encode_odometry(golden_msg()))
    assert (msg.x_m, msg.y_m, msg.z_m) == (1.5, -2.25, 0.125)
    assert msg.frame_id == "camera_init" and msg.child_frame_id == "body"
    assert msg.stamp_s == pytest.approx(1_700_000_000.123456789, abs=1e-6)
    assert msg.yaw_rad == pytest.approx(0.6)


@pytest.mark.parametrize("big_endian", [False, True])
def test_decode_inverts_encode_for_random_poses(big_endian):
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        msg = OdometryMsg(int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9)),
                          "camera_init" if rng.random() < 0.5 else "odom",
                          "body" + "x" * int(rng.integers(0, 9)),
                          *(float(v) for v in rng.uniform(-100, 100, 3)), *(float(v) for v in q),
                          pose_covariance=tuple(float(v) for v in rng.standard_normal(36)),
                          twist_linear_mps=tuple(float(v) for v in rng.standard_normal(3)),
                          twist_angular_radps=tuple(float(v) for v in rng.standard_normal(3)),
                          twist_covariance=tuple(float(v) for v in rng.standard_normal(36)))
        assert decode_odometry(encode_odometry(msg, big_endian=big_endian)) == msg


def test_string_lengths_change_the_alignment_of_the_pose():
    # "map" + NUL = 4 bytes, "base_link" + NUL = 10: the pose starts at body offset 8+4+4+4+10 = 30 -> 32
    msg = golden_msg(frame_id="map", child_frame_id="base_link")
    body = encode_odometry(msg)[4:]
    assert struct.unpack_from("<d", body, 32) == (msg.x_m,)
    assert decode_odometry(encode_odometry(msg)) == msg


def test_planar_message_is_like_fast_lio2():
    msg = OdometryMsg.planar(12.5, 1.0, 2.0, -2.0)
    assert (msg.frame_id, msg.child_frame_id) == ("camera_init", "body")
    assert msg.twist_linear_mps == (0.0, 0.0, 0.0) and msg.twist_angular_radps == (0.0, 0.0, 0.0)
    assert (msg.stamp_sec, msg.stamp_nanosec) == (12, 500_000_000)
    assert msg.yaw_rad == pytest.approx(-2.0)


@pytest.mark.parametrize("yaw", [0.0, 0.5, -0.5, 3.0, -3.0, math.pi / 2])
def test_quaternion_to_yaw_inverts_yaw_to_quaternion(yaw):
    assert quaternion_to_yaw(*yaw_to_quaternion(yaw)) == pytest.approx(yaw)


def test_quaternion_to_yaw_ignores_pitch_and_roll_in_zyx_order():
    # q = Rz(yaw) * Ry(pitch) * Rx(roll)
    yaw, pitch, roll = 0.7, 0.2, -0.3
    cy, sy, cp, sp, cr, sr = (math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(roll / 2), math.sin(roll / 2))
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    assert quaternion_to_yaw(qx, qy, qz, qw) == pytest.approx(yaw)


# --- malformed payloads


def test_every_garbage_payload_raises_frame_error_quoting_the_bytes():
    for bad in garbage_payloads(golden_msg()):
        with pytest.raises(FrameError) as ei:
            decode_odometry(bad)
        assert "bytes:" in str(ei.value)


def test_short_payload_is_a_frame_error_naming_its_length():
    with pytest.raises(FrameError, match=r"2 bytes.*\(bytes: 00 01\)"):
        decode_odometry(b"\x00\x01")


def test_truncated_body_is_a_frame_error():
    with pytest.raises(FrameError, match="truncated"):
        decode_odometry(encode_odometry(golden_msg())[:500])


def test_xcdr2_header_is_rejected():
    data = bytearray(encode_odometry(golden_msg()))
    data[1] = 0x07
    with pytest.raises(FrameError, match="encapsulation header 00 07"):
        decode_odometry(bytes(data))


def test_string_length_past_the_end_is_rejected():
    data = bytearray(encode_odometry(golden_msg()))
    struct.pack_into("<I", data, 4 + 24, 5000)  # child_frame_id length
    with pytest.raises(FrameError, match="child_frame_id length 5000 at body offset 24"):
        decode_odometry(bytes(data))


def test_string_without_nul_is_rejected():
    data = bytearray(encode_odometry(golden_msg()))
    data[4 + 23] = ord("x")  # the NUL of camera_init
    with pytest.raises(FrameError, match="not NUL-terminated"):
        decode_odometry(bytes(data))


@pytest.mark.parametrize("field", ["x_m", "qw"])
def test_nan_pose_is_rejected(field):
    with pytest.raises(FrameError, match="non-finite"):
        decode_odometry(encode_odometry(golden_msg(**{field: math.nan})))


def test_non_unit_quaternion_is_rejected():
    with pytest.raises(FrameError, match="not a unit quaternion"):
        decode_odometry(encode_odometry(golden_msg(qx=0.0, qy=0.0, qz=0.0, qw=0.0)))


def test_trailing_padding_up_to_three_bytes_is_accepted_but_more_is_not():
    data = encode_odometry(golden_msg())
    assert decode_odometry(data + b"\x00\x00\x00") == golden_msg()
    with pytest.raises(FrameError, match="unexpected bytes"):
        decode_odometry(data + b"\x00" * 8)


# --- frame transform


def test_frame_transform_rotates_then_translates_into_the_area_frame():
    tf = FrameTransform(origin_x_m=2.0, origin_y_m=1.0, rotation_rad=math.pi / 2)
    x, y, yaw = tf.to_area(1.0, 0.0, 0.0)  # 1 m along the LiDAR's start heading, which points along area +y
    assert (x, y, yaw) == pytest.approx((2.0, 2.0, math.pi / 2))


def test_frame_transform_wraps_yaw_and_to_odom_inverts_to_area():
    tf = FrameTransform(origin_x_m=-3.0, origin_y_m=4.0, rotation_rad=2.5)
    x, y, yaw = tf.to_area(1.0, -2.0, 2.0)
    assert -math.pi < yaw <= math.pi
    assert tf.to_odom(x, y, yaw) == pytest.approx((1.0, -2.0, 2.0))
