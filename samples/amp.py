"""Realistic AMP sample bags, written with the real writer libraries (rosbags, mcap).

Used by `make demo`, the tests and the benchmarks. Three 30 Hz cameras (jittered stamps, occasional
dropped frames, CameraInfo with every frame), three Piper arms at 200 Hz (feedback and commands,
jittered), odometry at 50 Hz. Joint angles follow known smooth functions of time
(`joint_trajectory`) so tests can check resampling and kinematics against an independent computation.
`faults` injects the bad inputs the converter must reject.
"""

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

NS = 1_000_000_000
FORMATS = ("ros1", "ros2-mcap", "ros2-sqlite", "mcap")
IMAGE_KINDS = ("jpeg", "png", "rgb8", "bgr8")
FAULTS = (
    "nan_joint",
    "joint_out_of_limit",
    "non_monotonic",
    "duplicate_stamps",
    "unknown_encoding",
    "intrinsics_of_another_size",  # CameraInfo K of an image twice as large (principal point outside)
)  # plus "missing:<role>" for any rig role, and "silent:<role>": no messages from 40 % to 70 % of the bag

TOPICS = {
    "front": "/camera_f/color/image_raw",
    "left_wrist": "/camera_l/color/image_raw",
    "right_wrist": "/camera_r/color/image_raw",
    "front_info": "/camera_f/color/camera_info",
    "left_wrist_info": "/camera_l/color/camera_info",
    "right_wrist_info": "/camera_r/color/camera_info",
    "left_arm": "/puppet/joint_left",
    "right_arm": "/puppet/joint_right",
    "camera_arm": "/puppet/joint_camera",
    "left_arm_command": "/master/joint_left",
    "right_arm_command": "/master/joint_right",
    "camera_arm_command": "/master/joint_camera",
    "base": "/odom",
}
CAMERA_INTRINSICS = dict(fx=494.55179, fy=493.91134, cx=314.61947, cy=221.95045)  # DaBai DC1, 640x480
DISTORTION = [0.095855, -0.122538, 0.003246, 0.002270, 0.0]

# Smooth joint motion inside every limit of both Piper variants: mid + amp·sin(2π f t + phase).
_MID = np.array([0.0, 1.2, -1.2, 0.0, 0.0, 0.0])
_AMP = np.array([0.6, 0.5, 0.5, 0.8, 0.6, 1.0])
_FREQ = np.array([0.11, 0.07, 0.09, 0.13, 0.17, 0.05])
_PHASE = {"left": 0.0, "right": 1.3, "camera": 2.1}
COMMAND_LEAD_S = 0.03  # the leader arm is slightly ahead of the follower


def joint_trajectory(arm: str, t_s: np.ndarray) -> np.ndarray:
    """Joint feedback [N, 7] at times `t_s` (s from bag start): 6 angles (rad) + gripper opening (m)."""
    t = np.asarray(t_s, dtype=np.float64)[:, None]
    phase = _PHASE[arm]
    q = _MID + _AMP * np.sin(2 * np.pi * _FREQ * t + phase + np.arange(6))
    grip = 0.035 + 0.03 * np.sin(2 * np.pi * 0.2 * t + phase)
    return np.concatenate([q, grip], axis=1)


def base_trajectory(t_s: np.ndarray) -> np.ndarray:
    t = np.asarray(t_s, dtype=np.float64)
    return np.stack([0.1 * np.sin(0.5 * t), 0.2 * np.cos(0.3 * t)], axis=1)


@dataclass(frozen=True)
class SampleSpec:
    duration_s: float = 5.0
    fps: int = 30
    joint_hz: int = 200
    width: int = 640
    height: int = 480
    image: str = "jpeg"
    drop_probability: float = 0.01
    seed: int = 0
    start_ns: int = 1_700_000_000 * NS
    jpeg_quality: int = 90
    faults: frozenset[str] = field(default_factory=frozenset)
    # "textured"; "smooth": gradients and soft moving blobs, cheap to encode (as many real rooms);
    # "stripes": sharp 4-px stripes scrolling, a moving disc and a binary frame counter (simple synthetic
    # content whose every frame differs: the fixed-cost benchmark's bag)
    scene: str = "textured"


class SceneRenderer:
    """Frames with texture, parallax-like pan and moving objects; vectorised, no per-pixel loops."""

    def __init__(self, role_seed: int, width: int, height: int) -> None:
        rng = np.random.default_rng(role_seed)
        self.w, self.h = width, height
        noise = rng.integers(0, 256, (height * 2 // 8, width * 2 // 8, 3), dtype=np.uint8)
        tex = cv2.resize(noise, (width * 2, height * 2), interpolation=cv2.INTER_CUBIC)
        tex = cv2.GaussianBlur(tex, (0, 0), 3)
        for _ in range(12):  # furniture-like blocks
            x, y = rng.integers(0, width * 2 - 80), rng.integers(0, height * 2 - 80)
            colour = tuple(int(c) for c in rng.integers(30, 230, 3))
            cv2.rectangle(
                tex, (int(x), int(y)), (int(x + rng.integers(40, 300)), int(y + rng.integers(40, 200))), colour, -1
            )
        self.texture = cv2.GaussianBlur(tex, (0, 0), 1.2)
        self.grain = [rng.normal(0, 3, (height, width, 1)).astype(np.int16) for _ in range(4)]
        self.colours = [tuple(int(c) for c in rng.integers(0, 255, 3)) for _ in range(3)]

    def frame(self, t: float, k: int) -> np.ndarray:
        """An RGB frame at time t."""
        ox = int((self.w / 2) * (1 + np.sin(0.3 * t)))
        oy = int((self.h / 2) * (1 + np.sin(0.23 * t + 1)))
        img = self.texture[oy : oy + self.h, ox : ox + self.w].astype(np.int16) + self.grain[k % 4]
        img = np.clip(img, 0, 255).astype(np.uint8)
        for i, colour in enumerate(self.colours):
            cx = int(self.w * (0.5 + 0.35 * np.sin(0.8 * t + 2 * i)))
            cy = int(self.h * (0.5 + 0.3 * np.cos(0.6 * t + i)))
            cv2.circle(img, (cx, cy), 30 + 10 * i, colour, -1, lineType=cv2.LINE_AA)
        cv2.putText(img, f"{t:7.3f}s", (10, self.h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
        return img


class SmoothRenderer:
    """Frames of smooth gradients and soft blobs drifting slowly: what an encoder finds easy.
    Rendered at a quarter of the size and scaled up (smooth content loses nothing)."""

    def __init__(self, role_seed: int, width: int, height: int) -> None:
        rng = np.random.default_rng(role_seed)
        self.w, self.h = width, height
        h, w = max(1, height // 4), max(1, width // 4)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self.base = np.stack([xx / w * 180 + 40, yy / h * 160 + 50, (xx + yy) / (w + h) * 120 + 60], -1)
        self.colours = rng.integers(60, 220, (2, 3)).astype(np.float32)
        self.yy, self.xx, self.small = yy, xx, (w, h)

    def frame(self, t: float, k: int) -> np.ndarray:
        img = self.base.copy()
        w, h = self.small
        for i, colour in enumerate(self.colours):
            cx, cy = w * (0.5 + 0.25 * np.sin(0.2 * t + 2 * i)), h * (0.5 + 0.2 * np.cos(0.15 * t + i))
            blob = np.exp(-((self.xx - cx) ** 2 + (self.yy - cy) ** 2) / (2 * (10.0 + 4 * i) ** 2))[..., None]
            img = img * (1 - 0.6 * blob) + colour * 0.6 * blob
        return cv2.resize(np.clip(img, 0, 255).astype(np.uint8), (self.w, self.h), interpolation=cv2.INTER_LINEAR)


class StripesRenderer:
    """Sharp 4-px vertical stripes scrolling sideways, a disc moving on a circle and the frame number
    as a row of black/white squares (a binary counter): simple synthetic content, every frame new."""

    def __init__(self, role_seed: int, width: int, height: int) -> None:
        self.w, self.h = width, height
        self.phase = role_seed % 8
        self.yy, self.xx = np.mgrid[0:height, 0:width]

    def frame(self, t: float, k: int) -> np.ndarray:
        shift = int(t * 60) + self.phase  # 60 px/s
        stripes = (((self.xx + shift) // 4) % 2 * 200 + 28).astype(np.uint8)
        img = np.repeat(stripes[..., None], 3, axis=2)
        cx = int(self.w / 2 + self.w / 4 * np.cos(t))
        cy = int(self.h / 2 + self.h / 4 * np.sin(t))
        cv2.circle(img, (cx, cy), max(4, self.h // 8), (220, 60, 40), -1)
        size = max(4, self.w // 40)
        for bit in range(16):  # the counter: bit i of the frame number, white = 1
            colour = (255, 255, 255) if (k >> bit) & 1 else (0, 0, 0)
            x = self.w - (bit + 1) * (size + 2)
            cv2.rectangle(img, (x, 2), (x + size, 2 + size), colour, -1)
        return img


RENDERERS = {"textured": SceneRenderer, "smooth": SmoothRenderer, "stripes": StripesRenderer}


class _Sink:
    """One writer interface over rosbags' ROS 1 / ROS 2 writers and mcap's raw writer."""

    def __init__(self, path: Path, fmt: str) -> None:
        self.fmt = fmt
        self.ros1 = fmt == "ros1"
        self.typestore = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer

            self.writer = Writer(path)
            self.writer.set_compression(Writer.CompressionFormat.LZ4)
            self.writer.open()
        elif fmt in ("ros2-mcap", "ros2-sqlite"):
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
            self.writer = Writer(path, version=9, storage_plugin=plugin)
            self.writer.open()
        elif fmt == "mcap":
            from mcap.writer import Writer

            self._file = open(path, "wb")
            self.writer = Writer(self._file)
            self.writer.start(profile="ros2", library="activescale-sample")
            self._schemas: dict[str, int] = {}
        else:
            raise ValueError(f"unknown bag format {fmt!r}; choose one of {FORMATS}")

    def connection(self, topic: str, msgtype: str):
        if self.fmt == "mcap":
            if msgtype not in self._schemas:
                text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
                self._schemas[msgtype] = self.writer.register_schema(msgtype, "ros2msg", text.encode())
            return self.writer.register_channel(topic, "cdr", self._schemas[msgtype])
        return self.writer.add_connection(topic, msgtype, typestore=self.typestore)

    def write(self, conn, msgtype: str, log_ns: int, msg) -> None:
        if self.ros1:
            self.writer.write(conn, log_ns, self.typestore.serialize_ros1(msg, msgtype))
        elif self.fmt == "mcap":
            self.writer.add_message(
                conn, log_time=log_ns, data=bytes(self.typestore.serialize_cdr(msg, msgtype)), publish_time=log_ns
            )
        else:
            self.writer.write(conn, log_ns, self.typestore.serialize_cdr(msg, msgtype))

    def close(self) -> None:
        if self.fmt == "mcap":
            self.writer.finish()
            self._file.close()
        else:
            self.writer.close()


def _header(ts, ros1: bool, stamp_ns: int, frame_id: str, seq: int):
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    stamp = Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)
    if ros1:
        return Header(seq=seq, stamp=stamp, frame_id=frame_id)
    return Header(stamp=stamp, frame_id=frame_id)


def bag_path_for(folder: Path, name: str, fmt: str) -> Path:
    return folder / (f"{name}.bag" if fmt == "ros1" else f"{name}.mcap" if fmt == "mcap" else name)


CAMERAS = ("front", "left_wrist", "right_wrist")
ARMS = ("left", "right", "camera")


def _schedule(spec: SampleSpec, rng: np.random.Generator) -> tuple[list[tuple[int, str, int]], dict[str, np.ndarray]]:
    """Every stream's header stamps and the bag's messages in log-time order: (log time, role, index)."""
    faults = set(spec.faults)
    missing = {f.split(":", 1)[1] for f in faults if f.startswith("missing:")}
    silent = {f.split(":", 1)[1] for f in faults if f.startswith("silent:")}
    events: list[tuple[int, str, int]] = []
    stamps: dict[str, np.ndarray] = {}

    def add_stream(role: str, hz: float, jitter_s: float, drop: float = 0.0, offset_s: float = 0.0) -> None:
        if role in missing:
            return
        n = int(spec.duration_s * hz) + 1
        t = np.arange(n) / hz + offset_s + np.clip(rng.normal(0, jitter_s, n), -3 * jitter_s, 3 * jitter_s)
        keep = np.ones(n, dtype=bool)
        if drop > 0:
            keep[1:-1] = rng.random(n - 2) >= drop
        if role in silent:  # a stalled topic: nothing over 30 % of the bag
            keep &= (t < 0.4 * spec.duration_s) | (t >= 0.7 * spec.duration_s)
        t = t[keep]
        st = spec.start_ns + np.round(t * NS).astype(np.int64)
        stamps[role] = st
        latency = np.round(rng.uniform(0.5e-3, 1.5e-3, len(st)) * NS).astype(np.int64)
        events.extend((int(s + lat), role, i) for i, (s, lat) in enumerate(zip(st, latency)))

    for i, cam in enumerate(CAMERAS):
        add_stream(cam, spec.fps, 1e-3, spec.drop_probability, offset_s=0.004 * i)
        add_stream(f"{cam}_info", spec.fps, 1e-3, offset_s=0.004 * i)
    for arm in ARMS:
        add_stream(f"{arm}_arm", spec.joint_hz, 0.2e-3)
        add_stream(f"{arm}_arm_command", spec.joint_hz, 0.2e-3)
    add_stream("base", 50, 1e-3)
    events.sort()
    if "non_monotonic" in faults:
        stamps["left_arm"][100] = stamps["left_arm"][90]
    if "duplicate_stamps" in faults:
        stamps["left_arm"][100] = stamps["left_arm"][99]
    return events, stamps


class _Messages:
    """The message of each role at a stamp, in the sink's ROS version (faults injected as asked)."""

    def __init__(self, sink: _Sink, spec: SampleSpec, stamps: dict[str, np.ndarray]) -> None:
        self.ts, self.types, self.ros1 = sink.typestore, sink.typestore.types, sink.ros1
        self.spec, self.stamps, self.faults = spec, stamps, set(spec.faults)
        self.image_kind = "raw-bayer" if "unknown_encoding" in self.faults else spec.image
        image_type = (
            "sensor_msgs/msg/CompressedImage" if self.image_kind in ("jpeg", "png") else "sensor_msgs/msg/Image"
        )
        self.role_types = {
            **dict.fromkeys(CAMERAS, image_type),
            **{f"{c}_info": "sensor_msgs/msg/CameraInfo" for c in CAMERAS},
            **{f"{a}_arm": "sensor_msgs/msg/JointState" for a in ARMS},
            **{f"{a}_arm_command": "sensor_msgs/msg/JointState" for a in ARMS},
            "base": "nav_msgs/msg/Odometry",
        }
        self.renderers = {
            c: RENDERERS[spec.scene](spec.seed * 10 + i, spec.width, spec.height) for i, c in enumerate(CAMERAS)
        }
        scale = spec.width / 640
        self.fx, self.fy = CAMERA_INTRINSICS["fx"] * scale, CAMERA_INTRINSICS["fy"] * scale
        self.cx, self.cy = CAMERA_INTRINSICS["cx"] * scale, CAMERA_INTRINSICS["cy"] * scale
        if "intrinsics_of_another_size" in self.faults:
            self.fx, self.fy, self.cx, self.cy = 2 * self.fx, 2 * self.fy, 2 * self.cx + spec.width, 2 * self.cy

    def message(self, role: str, stamp: int, i: int):
        if role in self.renderers:
            return self.image(role, stamp, i)
        if role.endswith("_info"):
            return self.camera_info(role, stamp, i)
        if role == "base":
            return self.odometry(stamp, i)
        header = _header(self.ts, self.ros1, stamp, "", i)
        zeros7 = np.zeros(7)
        position = self.joints(role, i)
        names = [f"joint{k}" for k in range(7)]
        msgtype = self.types[self.role_types[role]]
        return msgtype(header=header, name=names, position=position, velocity=zeros7, effort=zeros7)

    def joints(self, role: str, i: int) -> np.ndarray:
        arm = role.split("_arm")[0]
        t = (self.stamps[role][i] - self.spec.start_ns) / NS
        lead = COMMAND_LEAD_S if role.endswith("_command") else 0.0
        pos = joint_trajectory(arm, np.array([t + lead]))[0]
        if role == "left_arm" and i == 50:
            if "nan_joint" in self.faults:
                pos[2] = np.nan
            if "joint_out_of_limit" in self.faults:
                pos[1] = -0.5
        return pos

    def image(self, role: str, stamp: int, i: int):
        spec, kind, msgtype = self.spec, self.image_kind, self.types[self.role_types[role]]
        header = _header(self.ts, self.ros1, stamp, f"camera_{role[0]}_color_optical_frame", i)
        rgb = self.renderers[role].frame((stamp - spec.start_ns) / NS, i)
        if kind in ("jpeg", "png"):
            ext, params = (
                (".jpg", [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg_quality])
                if kind == "jpeg"
                else (".png", [cv2.IMWRITE_PNG_COMPRESSION, 1])
            )
            ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
            return msgtype(header=header, format=kind, data=buf.reshape(-1))
        if kind == "raw-bayer":
            enc, data, step = "bayer_rggb8", rgb[:, :, 1].copy(), spec.width
        elif kind == "bgr8":
            enc, data, step = "bgr8", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), spec.width * 3
        else:
            enc, data, step = "rgb8", rgb, spec.width * 3
        return msgtype(
            header=header,
            height=spec.height,
            width=spec.width,
            encoding=enc,
            is_bigendian=0,
            step=step,
            data=np.ascontiguousarray(data).reshape(-1),
        )

    def camera_info(self, role: str, stamp: int, i: int):
        fx, fy, cx, cy, types = self.fx, self.fy, self.cx, self.cy, self.types
        header = _header(self.ts, self.ros1, stamp, f"camera_{role[0]}_color_optical_frame", i)
        K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        R = np.eye(3).reshape(-1)
        P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        fields = (
            dict(D=np.array(DISTORTION), K=K, R=R, P=P) if self.ros1 else dict(d=np.array(DISTORTION), k=K, r=R, p=P)
        )
        return types[self.role_types[role]](
            header=header,
            height=self.spec.height,
            width=self.spec.width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **fields,
        )

    def odometry(self, stamp: int, i: int):
        types = self.types
        header = _header(self.ts, self.ros1, stamp, "odom", i)
        v, w = base_trajectory(np.array([(stamp - self.spec.start_ns) / NS]))[0]
        if "nan_odom" in self.faults and i == 10:
            v = float("nan")
        V3, Tw = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Twist"]
        pose = types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        twist = types["geometry_msgs/msg/TwistWithCovariance"](
            twist=Tw(linear=V3(x=float(v), y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=float(w))),
            covariance=np.zeros(36),
        )
        return types[self.role_types["base"]](header=header, child_frame_id="base_link", pose=pose, twist=twist)


def write_sample_bag(path: str | Path, fmt: str = "ros1", spec: SampleSpec = SampleSpec()) -> Path:
    """Write one AMP episode to `path` (a `.bag`/`.mcap` file, or a rosbag2 folder) and return it."""
    path = Path(path)
    if path.exists():
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    path.parent.mkdir(parents=True, exist_ok=True)
    events, stamps = _schedule(spec, np.random.default_rng(spec.seed))
    sink = _Sink(path, fmt)
    messages = _Messages(sink, spec, stamps)
    conns = {role: sink.connection(TOPICS[role], messages.role_types[role]) for role in stamps}
    try:
        for log_ns, role, i in events:
            msg = messages.message(role, int(stamps[role][i]), i)
            sink.write(conns[role], messages.role_types[role], log_ns, msg)
    finally:
        sink.close()
    return path


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's AMP bags (ROS 1 and ROS 2/MCAP, JPEG and raw images) under `out/bags`: the folder
    to ingest, the ingest options, and what was written."""
    bags = out / "bags"
    variants = [("ros1", "jpeg", 0), ("ros2-mcap", "jpeg", 1), ("ros1", "rgb8", 2), ("mcap", "png", 3)]
    paths = []
    for fmt, image, seed in variants:
        path = bag_path_for(bags, f"amp_demo_{seed:02d}_{fmt.replace('-', '_')}_{image}", fmt)
        paths.append(write_sample_bag(path, fmt, SampleSpec(duration_s=4.0, image=image, seed=seed)))
    written = "\n".join([f"sample AMP bags in {bags}", *(f"  {p}" for p in paths)])
    return bags, ["--task", "find the cup behind the box and put it in the basket"], written
