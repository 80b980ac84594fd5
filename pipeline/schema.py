"""The bag schema of DESIGN.md: topics, message types and the typestore with our own types.

The custom `wifi_survey_msgs` types are defined from the `.msg` text shipped in `pipeline/msgs/`
and registered on top of the ROS 2 Humble store, so that every bag embeds their full definition.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import TYPE_CHECKING

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

PACKAGE = "wifi_survey_msgs"
CUSTOM_MSGS = ("WifiBss", "WifiScan", "SurveyEvent")

WIFI_SCAN = f"{PACKAGE}/msg/WifiScan"
WIFI_BSS = f"{PACKAGE}/msg/WifiBss"
SURVEY_EVENT = f"{PACKAGE}/msg/SurveyEvent"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
IMU = "sensor_msgs/msg/Imu"
TWIST = "geometry_msgs/msg/Twist"
JOY = "sensor_msgs/msg/Joy"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
BATTERY = "sensor_msgs/msg/BatteryState"

# Frames (REP-103/105).
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LASER_FRAME = "laser"
IMU_FRAME = "imu_link"

# topic -> message type, exactly DESIGN.md's table.
TOPICS: dict[str, str] = {
    "/wifi/scan": WIFI_SCAN,
    "/odom": ODOMETRY,
    "/tf": TF_MESSAGE,
    "/tf_static": TF_MESSAGE,
    "/scan": LASER_SCAN,
    "/imu/data_raw": IMU,
    "/cmd_vel": TWIST,
    "/joy": JOY,
    "/survey/pose": POSE_STAMPED,
    "/survey/event": SURVEY_EVENT,
    "/survey/speed_cap": SURVEY_EVENT,  # the speed governor's cap and why (robot/features/governor.py)
    "/battery": BATTERY,
    "/sim/ground_truth": ODOMETRY,
}


def msg_text(name: str) -> str:
    """Return the `.msg` definition text of one of our custom messages."""
    return resources.files("pipeline.msgs").joinpath(f"{name}.msg").read_text(encoding="utf-8")


def custom_types() -> dict:
    """Parse our `.msg` files into rosbags type definitions (all together: they nest)."""
    types: dict = {}
    for name in CUSTOM_MSGS:
        types.update(get_types_from_msg(msg_text(name), f"{PACKAGE}/msg/{name}"))
    return types


@cache
def typestore() -> Typestore:
    """The ROS 2 Humble typestore with `wifi_survey_msgs` registered (shared, built once)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(custom_types())
    return store
