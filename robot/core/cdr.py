"""Pre-built CDR bytes of the fixed-layout messages the session records at sensor rates.

/sim/ground_truth (100 Hz), /odom, /tf, /survey/pose, /imu/data_raw (25 Hz each) and /cmd_vel
(20 Hz) have a layout fixed by their frame names: only the stamp and a few doubles change from
one message to the next. Building the rosbags message objects (`robot.core.rosmsg`) and serializing
them (`Typestore.serialize_cdr`) cost ≈ 60 µs a message; here each encoder copies a template
serialized once by rosbags itself (so every constant byte, the frame strings and covariances
included, is rosbags' own) and packs the variable fields at their offsets (≈ 3 µs).
`tests/robot/test_cdr.py` checks every encoder against `serialize_cdr(robot.core.rosmsg.…)`, byte for
byte, on random values.

CDR (little endian): a 4-byte encapsulation header, then the fields, each aligned to its size
relative to the end of that header; a string is a uint32 length (with the NUL) and its bytes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import numpy as np

from pipeline import schema
from robot.core import rosmsg
from robot.devices import GroundTruth, ImuReport, LaserScanData, Pose2D, Twist

NS_PER_S = 1_000_000_000
_ENCAPSULATION = 4  # bytes before the CDR payload
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")  # position xyz, orientation xyzw
_TWIST = struct.Struct("<6d")  # linear xyz, angular xyz


def _align(offset: int, size: int) -> int:
    return offset + (-offset) % size


def _after_strings(offset: int, *strings: str) -> int:
    """Payload offset after CDR strings that start at `offset`."""
    for s in strings:
        offset = _align(offset, 4) + 4 + len(s.encode()) + 1
    return offset


def _template(msg: object, msgtype: str) -> bytes:
    return bytes(schema.typestore().serialize_cdr(msg, msgtype))


def _stamp(buf: bytearray, at: int, t_ns: int) -> None:
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    _STAMP.pack_into(buf, _ENCAPSULATION + at, sec, nanosec)


def _pose_values(p: Pose2D) -> tuple[float, ...]:
    half = p.yaw / 2
    return (float(p.x), float(p.y), 0.0, 0.0, 0.0, math.sin(half), math.cos(half))


def odometry_encoder(frame_id: str, child_frame_id: str, ground_truth: bool = False
                     ) -> Callable[[int, Pose2D, Twist], bytes]:
    """(t_ns, pose, body twist) → the bytes of `rosmsg.odometry(...)` with these frames and the
    odometry's covariances (`ground_truth`: the zero covariances of `rosmsg.ground_truth`)."""
    pose_cov, twist_cov = (rosmsg.GT_COV, rosmsg.GT_COV) if ground_truth else (
        rosmsg.ODOM_POSE_COV, rosmsg.ODOM_TWIST_COV)
    template = _template(rosmsg.odometry(0, Pose2D(0.0, 0.0, 0.0), Twist(), frame_id, child_frame_id,
                                         pose_cov, twist_cov), "nav_msgs/msg/Odometry")
    pose_at = _ENCAPSULATION + _align(_after_strings(8, frame_id, child_frame_id), 8)
    twist_at = pose_at + 8 * (7 + 36)

    def encode(t_ns: int, pose: Pose2D, twist: Twist) -> bytes:
        buf = bytearray(template)
        _stamp(buf, 0, t_ns)
        _POSE.pack_into(buf, pose_at, *_pose_values(pose))
        _TWIST.pack_into(buf, twist_at, float(twist.vx), float(twist.vy), 0.0, 0.0, 0.0, float(twist.wz))
        return bytes(buf)

    return encode


def ground_truth(gt: GroundTruth) -> bytes:
    """The bytes of `rosmsg.ground_truth(gt)`."""
    return _GROUND_TRUTH(gt.stamp_ns, gt.pose, gt.twist)


def pose_stamped_encoder(frame_id: str = schema.MAP_FRAME) -> Callable[[int, Pose2D], bytes]:
    """(t_ns, pose) → the bytes of `rosmsg.pose_stamped(t_ns, pose, frame_id)`."""
    template = _template(rosmsg.pose_stamped(0, Pose2D(0.0, 0.0, 0.0), frame_id), schema.POSE_STAMPED)
    pose_at = _ENCAPSULATION + _align(_after_strings(8, frame_id), 8)

    def encode(t_ns: int, pose: Pose2D) -> bytes:
        buf = bytearray(template)
        _stamp(buf, 0, t_ns)
        _POSE.pack_into(buf, pose_at, *_pose_values(pose))
        return bytes(buf)

    return encode


def planar_tf_encoder(parent: str, child: str) -> Callable[[int, Pose2D], bytes]:
    """(t_ns, pose) → the bytes of `rosmsg.tf_message([rosmsg.planar_transform(t_ns, parent, child,
    pose)])`: a /tf message with one planar transform."""
    zero = rosmsg.planar_transform(0, parent, child, Pose2D(0.0, 0.0, 0.0))
    template = _template(rosmsg.tf_message([zero]), "tf2_msgs/msg/TFMessage")
    # sequence length (uint32) at 0, the TransformStamped's stamp at 4
    tf_at = _ENCAPSULATION + _align(_after_strings(12, parent, child), 8)

    def encode(t_ns: int, pose: Pose2D) -> bytes:
        buf = bytearray(template)
        _stamp(buf, 4, t_ns)
        half = pose.yaw / 2
        _POSE.pack_into(buf, tf_at, pose.x, pose.y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
        return bytes(buf)

    return encode


def imu_encoder(frame_id: str = schema.IMU_FRAME) -> Callable[[ImuReport], bytes]:
    """report → the bytes of `rosmsg.imu(report, frame_id=frame_id)` (no orientation)."""
    zero = ImuReport(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    template = _template(rosmsg.imu(zero, frame_id=frame_id), schema.IMU)
    orientation_at = _ENCAPSULATION + _align(_after_strings(8, frame_id), 8)
    gyro_at = orientation_at + 8 * (4 + 9)
    accel_at = gyro_at + 8 * (3 + 9)
    vec = struct.Struct("<3d")

    def encode(report: ImuReport) -> bytes:
        buf = bytearray(template)
        _stamp(buf, 0, report.stamp_ns)
        g, a = report.gyro, report.accel
        vec.pack_into(buf, gyro_at, float(g[0]), float(g[1]), float(g[2]))
        vec.pack_into(buf, accel_at, float(a[0]), float(a[1]), float(a[2]))
        return bytes(buf)

    return encode


def laser_scan_encoder(frame_id: str = schema.LASER_FRAME) -> Callable[[LaserScanData], bytes]:
    """scan → the bytes of `rosmsg.laser_scan(scan, frame_id)` (variable length: the two float32
    arrays follow seven float32 fields, all 4-byte aligned)."""
    frame = frame_id.encode() + b"\0"
    head = struct.Struct(f"<4siII{len(frame)}s{(-(12 + len(frame))) % 4}x7fI")
    encapsulation = _TWIST_HEADER
    count = struct.Struct("<I")

    def encode(scan: LaserScanData) -> bytes:
        sec, nanosec = divmod(int(scan.stamp_ns), NS_PER_S)
        ranges = np.asarray(scan.ranges, dtype="<f4")
        intensities = np.asarray(scan.intensities, dtype="<f4")
        return b"".join((
            head.pack(encapsulation, sec, nanosec, len(frame), frame, float(scan.angle_min),
                      float(scan.angle_max), float(scan.angle_increment), float(scan.time_increment),
                      float(scan.scan_time), float(scan.range_min), float(scan.range_max), len(ranges)),
            ranges.tobytes(), count.pack(len(intensities)), intensities.tobytes(),
        ))

    return encode


def twist(cmd: Twist) -> bytes:
    """The bytes of `rosmsg.twist(cmd)`."""
    return _TWIST_HEADER + _TWIST.pack(float(cmd.vx), float(cmd.vy), 0.0, 0.0, 0.0, float(cmd.wz))


_GROUND_TRUTH = odometry_encoder(schema.MAP_FRAME, schema.BASE_FRAME, ground_truth=True)
_TWIST_HEADER = _template(rosmsg.twist(Twist()), "geometry_msgs/msg/Twist")[:_ENCAPSULATION]
