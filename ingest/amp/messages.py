"""Decoding the ROS messages AMP records, by message type (never by topic name).

ROS 1 types come out of rosbags with ROS 2 names but ROS 1 field names (`D`, `K`), so both spellings
are accepted.
"""

import struct
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ingest.amp.errors import CameraInfoError, ImageEncodingError, JointValueError
from transforms.intrinsics import fov_from_focal, intrinsics_problem

# `msg: Any` below: rosbags builds each message class at run time from the bag's own definitions.

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"

IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
BASE_TYPES = (ODOMETRY, TWIST, TWIST_STAMPED)

RAW_ENCODINGS = ("rgb8", "bgr8", "yuv422", "uyvy", "yuv422_yuy2", "yuyv")
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")


def header_stamp_ns(msg: Any) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return 0
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def raw_header_stamp_ns(raw: bytes, ros2: bool) -> int:
    """The std_msgs/Header stamp of a serialized message that begins with a header (Image,
    CompressedImage, CameraInfo), read from its bytes without deserializing the payload.

    ROS 1: seq (uint32), then stamp sec, nsec (uint32, little endian). ROS 2 CDR: a 4-byte
    encapsulation header (its second byte 1 = little endian), then stamp sec (int32), nanosec (uint32)."""
    if ros2:
        order = "<" if raw[1] & 1 else ">"
        sec, nsec = struct.unpack_from(f"{order}iI", raw, 4)
    else:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def message_time_ns(msg: Any, log_time_ns: int, time_source: str) -> int:
    """The header stamp (where set and asked for), else the bag's log time."""
    if time_source == "header":
        stamp = header_stamp_ns(msg)
        if stamp > 0:
            return stamp
    return int(log_time_ns)


def is_jpeg(msg: Any, msgtype: str) -> bool:
    """A CompressedImage holding a JPEG (format like "jpeg", "bgr8; jpeg compressed bgr8")."""
    if msgtype != COMPRESSED_IMAGE:
        return False
    fmt = msg.format.lower()
    return ("jpeg" in fmt or "jpg" in fmt) and "compresseddepth" not in fmt


def decode_image(msg: Any, msgtype: str) -> tuple[np.ndarray, str]:
    """An HxWx3 uint8 image and its PyAV pixel format (`rgb24` or `bgr24`), without copying channels."""
    if msgtype == IMAGE:
        enc = msg.encoding.lower()
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        data = np.asarray(msg.data, dtype=np.uint8)
        if enc not in RAW_ENCODINGS:
            raise ImageEncodingError(f"Image encoding {msg.encoding!r} is not supported (use one of {RAW_ENCODINGS})")
        bytes_per_px = 3 if enc in ("rgb8", "bgr8") else 2
        if step < w * bytes_per_px or data.size < h * step:
            raise ImageEncodingError(f"Image {w}x{h} {enc}: {data.size} bytes for step {step}")
        rows = data[: h * step].reshape(h, step)[:, : w * bytes_per_px]
        if enc == "rgb8":
            return rows.reshape(h, w, 3), "rgb24"
        if enc == "bgr8":
            return rows.reshape(h, w, 3), "bgr24"
        packed = np.ascontiguousarray(rows).reshape(h, w, 2)
        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        return cv2.cvtColor(packed, code), "bgr24"
    if msgtype == COMPRESSED_IMAGE:
        fmt = msg.format.lower()
        if not any(f in fmt for f in COMPRESSED_FORMATS) or "compresseddepth" in fmt:
            raise ImageEncodingError(f"CompressedImage format {msg.format!r} is not supported (jpeg or png)")
        image = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise ImageEncodingError(f"CompressedImage ({msg.format}) bytes do not decode")
        return image, "bgr24"
    raise ImageEncodingError(f"message type {msgtype} is not an image")


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str
    distortion: tuple[float, ...]

    @property
    def fov_x(self) -> float:
        return float(fov_from_focal(self.width, self.fx))

    @property
    def fov_y(self) -> float:
        return float(fov_from_focal(self.height, self.fy))


def camera_info(msg: Any) -> Intrinsics:
    k = np.asarray(getattr(msg, "k", None) if hasattr(msg, "k") else msg.K, dtype=np.float64)
    d = np.asarray(getattr(msg, "d", None) if hasattr(msg, "d") else msg.D, dtype=np.float64)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise CameraInfoError(f"CameraInfo K is not a valid pinhole matrix: {k.tolist()}")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise CameraInfoError(f"CameraInfo has no resolution ({msg.width}x{msg.height})")
    problem = intrinsics_problem(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(msg.width), int(msg.height))
    if problem is not None:  # its fov would be wrong: the episode fails rather than store it
        raise CameraInfoError(f"CameraInfo K: {problem}")
    return Intrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=float(k[0]),
        fy=float(k[4]),
        cx=float(k[2]),
        cy=float(k[5]),
        distortion_model=str(msg.distortion_model),
        distortion=tuple(float(v) for v in d),
    )


def joint_positions(msg: Any, expected: int = 7) -> np.ndarray:
    """Piper JointState: 6 joint angles (rad) then the gripper opening (m)."""
    pos = np.asarray(msg.position, dtype=np.float64)
    if pos.size < expected:
        raise JointValueError(f"JointState has {pos.size} positions, expected {expected} (6 joints + gripper)")
    return pos[:expected]


def base_velocity(msg: Any, msgtype: str) -> tuple[float, float]:
    """Forward linear and yaw angular velocity (v, ω)."""
    twist = msg.twist.twist if msgtype == ODOMETRY else msg.twist if msgtype == TWIST_STAMPED else msg
    return float(twist.linear.x), float(twist.angular.z)
