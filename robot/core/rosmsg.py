"""Device data classes → ROS 2 message objects (rosbags dataclasses of `pipeline.schema.typestore()`).

Pure converters: no IO, no state. The recorder serializes what these return. Frames follow
`pipeline.schema` (REP-103/105); stamps are integer ns from the session clock.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pipeline import schema
from robot.devices import (
    GroundTruth,
    ImuReport,
    LaserScanData,
    Pose2D,
    SpeedReport,
    Twist,
    WifiScan,
)

NS_PER_S = 1_000_000_000

# Static transforms of the X3 URDF (research/hardware.md §1.5): child frame → (xyz, rpy).
STATIC_TRANSFORMS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    schema.LASER_FRAME: ((0.0435, 0.0, 0.11), (0.0, 0.0, 0.0)),
    schema.IMU_FRAME: ((-0.06, 0.01, 0.01), (0.0, math.pi, math.pi / 2)),
}

# Covariances (row-major 6×6 over x, y, z, roll, pitch, yaw). z/roll/pitch are fixed for a
# planar robot, so they get a huge variance, as ROS planar odometry drivers do.
_PLANAR_FIXED = 1e6
ODOM_POSE_COV = np.diag([1e-3, 1e-3, _PLANAR_FIXED, _PLANAR_FIXED, _PLANAR_FIXED, 1e-2]).ravel()
ODOM_TWIST_COV = np.diag([1e-3, 1e-3, _PLANAR_FIXED, _PLANAR_FIXED, _PLANAR_FIXED, 1e-3]).ravel()
GT_COV = np.zeros(36)  # ground truth is exact
IMU_GYRO_COV = np.diag([2.5e-5, 2.5e-5, 2.5e-5]).ravel()
IMU_ACCEL_COV = np.diag([2.5e-3, 2.5e-3, 2.5e-3]).ravel()
IMU_NO_ORIENTATION_COV = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])  # REP-145: orientation not provided


def _t(name: str) -> Any:
    return schema.typestore().types[name]


def stamp(t_ns: int) -> Any:
    """Integer ns → builtin_interfaces/msg/Time."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return _t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(t_ns: int, frame_id: str) -> Any:
    """std_msgs/msg/Header."""
    return _t("std_msgs/msg/Header")(stamp=stamp(t_ns), frame_id=frame_id)


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX (yaw, pitch, roll) rotation, as tf2's setRPY."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad) of a quaternion (planar robots: the only angle that matters)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat(yaw: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _pose(p: Pose2D) -> Any:
    point = _t("geometry_msgs/msg/Point")(x=float(p.x), y=float(p.y), z=0.0)
    return _t("geometry_msgs/msg/Pose")(position=point, orientation=_quat(p.yaw))


def twist(cmd: Twist) -> Any:
    """geometry_msgs/msg/Twist."""
    return _t("geometry_msgs/msg/Twist")(linear=_vec3(cmd.vx, cmd.vy), angular=_vec3(0.0, 0.0, cmd.wz))


def odometry(
    t_ns: int,
    pose: Pose2D,
    body_twist: Twist,
    frame_id: str = schema.ODOM_FRAME,
    child_frame_id: str = schema.BASE_FRAME,
    pose_cov: np.ndarray = ODOM_POSE_COV,
    twist_cov: np.ndarray = ODOM_TWIST_COV,
) -> Any:
    """nav_msgs/msg/Odometry: pose in `frame_id`, twist in the child (body) frame."""
    return _t("nav_msgs/msg/Odometry")(
        header=header(t_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=_pose(pose), covariance=pose_cov.copy()),
        twist=_t("geometry_msgs/msg/TwistWithCovariance")(
            twist=twist(body_twist), covariance=twist_cov.copy()
        ),
    )


def ground_truth(gt: GroundTruth) -> Any:
    """The simulator's true pose as nav_msgs/msg/Odometry, frame map → base_link."""
    return odometry(gt.stamp_ns, gt.pose, gt.twist, schema.MAP_FRAME, schema.BASE_FRAME, GT_COV, GT_COV)


def transform(t_ns: int, parent: str, child: str, xyz: tuple[float, float, float],
              quat: tuple[float, float, float, float]) -> Any:
    """geometry_msgs/msg/TransformStamped."""
    tf = _t("geometry_msgs/msg/Transform")(
        translation=_vec3(*xyz),
        rotation=_t("geometry_msgs/msg/Quaternion")(x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
    )
    return _t("geometry_msgs/msg/TransformStamped")(
        header=header(t_ns, parent), child_frame_id=child, transform=tf
    )


def planar_transform(t_ns: int, parent: str, child: str, pose: Pose2D) -> Any:
    """A 2-D pose as a TransformStamped parent → child."""
    return transform(t_ns, parent, child, (pose.x, pose.y, 0.0), (0.0, 0.0, math.sin(pose.yaw / 2),
                                                                  math.cos(pose.yaw / 2)))


def tf_message(transforms: list[Any]) -> Any:
    """tf2_msgs/msg/TFMessage."""
    return _t("tf2_msgs/msg/TFMessage")(transforms=list(transforms))


def static_tf(t_ns: int) -> Any:
    """The /tf_static message: base_link → laser and base_link → imu_link."""
    return tf_message(
        [
            transform(t_ns, schema.BASE_FRAME, child, xyz, quaternion_from_rpy(*rpy))
            for child, (xyz, rpy) in STATIC_TRANSFORMS.items()
        ]
    )


def wifi_scan(scan: WifiScan) -> Any:
    """wifi_survey_msgs/msg/WifiScan: header.stamp = scan end, per-BSS `seen` times."""
    bss_cls = _t(schema.WIFI_BSS)
    bss = [
        bss_cls(
            bssid=b.bssid,
            ssid=b.ssid,
            frequency_mhz=int(b.frequency_mhz),
            rssi_dbm=int(b.rssi_dbm),
            seen=stamp(b.seen_ns),
        )
        for b in scan.bss
    ]
    return _t(schema.WIFI_SCAN)(
        header=header(scan.end_ns, schema.BASE_FRAME),
        scan_start=stamp(scan.start_ns),
        scan_end=stamp(scan.end_ns),
        iface=scan.iface,
        backend=scan.backend,
        frequencies_mhz=np.asarray(scan.frequencies_mhz, dtype=np.uint32),
        bss=bss,
    )


def laser_scan(scan: LaserScanData, frame_id: str = schema.LASER_FRAME) -> Any:
    """sensor_msgs/msg/LaserScan."""
    return _t(schema.LASER_SCAN)(
        header=header(scan.stamp_ns, frame_id),
        angle_min=float(scan.angle_min),
        angle_max=float(scan.angle_max),
        angle_increment=float(scan.angle_increment),
        time_increment=float(scan.time_increment),
        scan_time=float(scan.scan_time),
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=np.asarray(scan.ranges, dtype=np.float32),
        intensities=np.asarray(scan.intensities, dtype=np.float32),
    )


def imu(report: ImuReport, orientation_yaw: float | None = None, frame_id: str = schema.IMU_FRAME) -> Any:
    """sensor_msgs/msg/Imu from a raw board report; orientation covariance −1 when not provided."""
    if orientation_yaw is None:
        orientation = _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)
        orientation_cov = IMU_NO_ORIENTATION_COV.copy()
    else:
        orientation = _quat(orientation_yaw)
        orientation_cov = np.diag([1e-2, 1e-2, 1e-2]).ravel()
    return _t(schema.IMU)(
        header=header(report.stamp_ns, frame_id),
        orientation=orientation,
        orientation_covariance=orientation_cov,
        angular_velocity=_vec3(*report.gyro),
        angular_velocity_covariance=IMU_GYRO_COV.copy(),
        linear_acceleration=_vec3(*report.accel),
        linear_acceleration_covariance=IMU_ACCEL_COV.copy(),
    )


def joy(t_ns: int, axes: tuple[float, ...], buttons: tuple[int, ...]) -> Any:
    """sensor_msgs/msg/Joy (raw operator input)."""
    return _t(schema.JOY)(
        header=header(t_ns, ""),
        axes=np.asarray(axes, dtype=np.float32),
        buttons=np.asarray(buttons, dtype=np.int32),
    )


def pose_stamped(t_ns: int, pose: Pose2D, frame_id: str = schema.MAP_FRAME) -> Any:
    """geometry_msgs/msg/PoseStamped."""
    return _t(schema.POSE_STAMPED)(header=header(t_ns, frame_id), pose=_pose(pose))


def survey_event(t_ns: int, kind: str, label: str = "", x: float = math.nan, y: float = math.nan,
                 data: str = "") -> Any:
    """wifi_survey_msgs/msg/SurveyEvent (frame map)."""
    return _t(schema.SURVEY_EVENT)(
        header=header(t_ns, schema.MAP_FRAME), kind=kind, label=label, x=float(x), y=float(y), data=data
    )


def battery(report: SpeedReport) -> Any:
    """sensor_msgs/msg/BatteryState from the board's voltage (the only field the X3 reports)."""
    cls = _t(schema.BATTERY)
    nan = math.nan
    return cls(
        header=header(report.stamp_ns, schema.BASE_FRAME),
        voltage=float(report.battery_v),
        temperature=nan,
        current=nan,
        charge=nan,
        capacity=nan,
        design_capacity=nan,
        percentage=nan,
        power_supply_status=cls.POWER_SUPPLY_STATUS_UNKNOWN,
        power_supply_health=cls.POWER_SUPPLY_HEALTH_UNKNOWN,
        power_supply_technology=cls.POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
        present=True,
        cell_voltage=np.zeros(0, np.float32),
        cell_temperature=np.zeros(0, np.float32),
        location="",
        serial_number="",
    )
