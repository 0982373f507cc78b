"""One EgoVerse Zarr v3 episode → workspace: poses → 23-D frame table; JPEG frames → one mp4, encoded once.

Mapping (ego_formats.md §1.2–1.6, ARCHITECTURE.md §2.1), all poses in the recording's SLAM world frame:
- Arrays are cut to `attrs.total_frames` (the time axis is padded to a multiple of 100).
- Poses are stored xyz + **wxyz**; the contract is xyzw. A row is "not tracked" when any component
  is ≥ the 1e9 sentinel or the whole row is zero; such rows are masked and never used as a pose.
  A tracked row whose quaternion is zero or not unit is an error, not a dropout.
- state 0–6 / 7–13: left / right wrist (`obs_wrist_pose`) or palm (`obs_ee_pose`), per the config.
- state 14–20: `obs_head_pose`, the upright RGB camera (+x right, +y down, +z forward = OpenCV optical).
- state 21 / 22: masked (human hands have no gripper opening).
- action: the next frame's poses (the last repeats), masked where the next frame is not tracked.
- camera pose 9-D: head pose + fov from `attrs.intrinsics.front_1` (3×4 [K|0]) or
  `attrs.camera_intrinsics` {fx, fy, cx, cy} (Scale) and the JPEG size.
- `annotations` ({text, start_idx, end_idx}) → subtask spans; a span outside the episode is dropped
  with a warning, the episode is kept.
"""

import json
import logging
import warnings
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import zarr
from zarr.errors import UnstableSpecificationWarning

import schemas
from core.video import StreamEncoder, codec_by_name, cores_per_task
from core.workspace import Workspace
from ingest.converter import Outcome
from ingest.egoverse import EgoverseJob
from ingest.egoverse.errors import (
    EmbodimentError,
    ImageDecodeError,
    PoseQuaternionError,
    UnsafePathError,
    ZarrDataError,
    ZarrLayoutError,
)
from ingest.egoverse.settings import EgoverseConfig
from ingest.writer import (
    CameraFile,
    EpisodeMeta,
    human_episode_arrays,
    write_episode,
)
from schemas.arrow import fixed_list
from transforms import se3
from transforms.intrinsics import fov_yx

SOURCE = "egoverse"
CONVERTER_VERSION = "egoverse-1"
log = logging.getLogger(__name__)

IMAGE_KEY = "images.front_1"
HAND_KEYS = {"wrist": "obs_wrist_pose", "palm": "obs_ee_pose"}
SCENE_ATTRS = ("scene", "scene_desc", "scene_id", "environment_id", "objects", "lab")
READ_BLOCK = 64  # JPEG blobs read from the store at a time (bounded memory)

RAW_COLUMNS = [
    pa.field("egoverse.rgb_timestamp_ns", pa.int64()),
    pa.field("egoverse.left.other_hand_pose", pa.list_(pa.float32(), 7)),  # the pose not used above, xyzw
    pa.field("egoverse.right.other_hand_pose", pa.list_(pa.float32(), 7)),
    pa.field("egoverse.left.keypoints", pa.list_(pa.float32(), 63)),  # 21×3 MANO order, world frame
    pa.field("egoverse.right.keypoints", pa.list_(pa.float32(), 63)),
    pa.field("egoverse.left.tracked", pa.bool_()),
    pa.field("egoverse.right.tracked", pa.bool_()),
]
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)


def embodiment_arms(name: str) -> tuple[str, ...]:
    """Both naming schemes (`aria_bimanual`, `human_bimanual`, `mecka_right_arm`, ...) → the arms tracked."""
    parts = str(name).lower().split("_", 1)
    vendor, kind = (parts + [""])[:2]
    if vendor in ("eve", "eva") or not kind:
        raise EmbodimentError(f"embodiment {name!r} is not a human one (EgoVerse robot episodes are not ingested here)")
    arms = {"bimanual": ("left", "right"), "left_arm": ("left",), "right_arm": ("right",)}.get(kind)
    if arms is None:
        raise EmbodimentError(f"embodiment {name!r}: expected <vendor>_bimanual, _left_arm or _right_arm")
    return arms


def content_hash(path: Path) -> str:
    """sha256 over the group's files (names and bytes); a link in it that leads out of the group is
    refused first (zarr would read through it)."""
    import hashlib

    group, entries = path.resolve(), list(path.rglob("*"))
    for link in (p for p in entries if p.is_symlink()):
        if not link.resolve().is_relative_to(group):
            raise UnsafePathError(f"{link} is a link to {link.resolve()}, outside the group {group}: not read")
    digest = hashlib.sha256()
    for file in sorted(p for p in entries if p.is_file()):
        digest.update(file.relative_to(path).as_posix().encode())
        with open(file, "rb") as f:
            while chunk := f.read(8 << 20):
                digest.update(chunk)
    return f"sha256:{digest.hexdigest()}"


def _members(group, path: Path) -> dict:
    """The group's arrays by name, each array's zarr.json read here so that a broken one is named.

    (zarr's own listing reads every member's metadata and fails as a whole, naming no file.)"""
    members = {}
    for meta in sorted(path.glob("*/zarr.json")):
        key = meta.parent.name
        try:
            json.loads(meta.read_bytes())
            node = group[key]
        except Exception as exc:  # JSON, unknown codec, bad shape: zarr raises several kinds
            raise ZarrLayoutError(
                f"array {key!r}: {meta} is not valid array metadata ({type(exc).__name__}: {exc})"
            ) from exc
        if isinstance(node, zarr.Array):
            members[key] = node
    return members


def _read(arr, key: str, selection: slice, path: Path):
    """arr[selection], with a failing chunk (checksum, truncation, codec) named by array and folder."""
    try:
        return arr[selection]
    except Exception as exc:
        raise ZarrDataError(
            f"array {key!r} frames {selection.start or 0}..{selection.stop}: stored bytes under {path / key} "
            f"do not read ({type(exc).__name__}: {exc}); the chunk or shard file is corrupted or truncated"
        ) from exc


def _array(members: dict, path: Path, key: str, n: int, width: int | None = None, required: bool = True):
    if key not in members:
        if required:
            raise ZarrLayoutError(f"missing array {key!r}")
        return None
    arr = members[key]
    if arr.shape[0] < n:
        raise ZarrLayoutError(f"attrs.total_frames is {n} but {key!r} holds only {arr.shape[0]} frames")
    stored = arr.nchunks_initialized
    # zarr reads a chunk it cannot find as its fill value, without a word. Writers skip all-zero chunks
    # too, so only a pose array's are worth a warning: there zeros mean "not tracked".
    if stored < arr.nchunks and width == 7:
        log.warning(
            "%s/%s: %d of %d chunks are not stored and read as zeros (a deleted chunk file, or all zeros when "
            "written); all-zero pose rows are masked as not tracked",
            path,
            key,
            arr.nchunks - stored,
            arr.nchunks,
        )
    values = np.asarray(_read(arr, key, slice(0, n), path), dtype=np.float64)
    if width is not None and (values.ndim != 2 or values.shape[1] != width):
        raise ZarrLayoutError(f"{key!r} has shape {list(arr.shape)}, expected [T, {width}]")
    return values


def _poses(rows: np.ndarray, key: str, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """xyz+wxyz rows → (xyz+xyzw poses, tracked mask); untracked rows (sentinel / all zeros) are zeroed."""
    finite = np.all(np.isfinite(rows), axis=1)
    sentinel = np.any(np.abs(np.where(np.isfinite(rows), rows, 0)) >= threshold, axis=1)
    zero = np.all(rows == 0, axis=1)
    tracked = finite & ~sentinel & ~zero
    pose = np.zeros_like(rows)
    pose[:, :3] = rows[:, :3]
    pose[:, 3:] = rows[:, [4, 5, 6, 3]]  # wxyz → xyzw
    unit = se3.check_unit_quaternions(pose[:, 3:])
    bad = tracked & ~unit
    if bad.any():
        row = int(np.argmax(bad))
        raise PoseQuaternionError(
            f"{key!r} frame {row}: quaternion (wxyz) {np.round(rows[row, 3:], 4).tolist()} has norm "
            f"{np.linalg.norm(rows[row, 3:]):.4f}; a tracked pose needs a unit quaternion"
        )
    pose[~tracked] = 0.0
    return pose, tracked


def _intrinsics(attrs: dict, size: tuple[int, int]) -> tuple[float, float, float, float] | None:
    """fx, fy, cx, cy in pixels of the stored JPEGs (`size` = H, W), from any form the public
    converters write: `intrinsics.front_1` 3×4 [K|0] (at the stored size); `camera_intrinsics`
    {fx, fy, cx, cy[, width, height]} (Scale); `intrinsics` {w, h, fl_x, fl_y, cx, cy, k1, …}
    (Mecka, for its 1920×1080 source). Where the form names the image size it was measured at, the
    values are rescaled to the stored size."""
    height, width = size

    def scaled(fx, fy, cx, cy, at_w=None, at_h=None):
        sx = width / float(at_w) if at_w else 1.0
        sy = height / float(at_h) if at_h else 1.0
        return float(fx) * sx, float(fy) * sy, float(cx) * sx, float(cy) * sy

    intr = attrs.get("intrinsics")
    if isinstance(intr, dict) and intr.get("front_1") is not None:
        k = np.asarray(intr["front_1"], dtype=np.float64)
        if k.shape not in ((3, 4), (3, 3)):
            raise ZarrLayoutError(f"attrs.intrinsics.front_1 has shape {list(k.shape)}, expected 3x4 [K|0]")
        return scaled(k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    if isinstance(intr, dict) and all(key in intr for key in ("fl_x", "fl_y", "cx", "cy")):  # Mecka
        return scaled(intr["fl_x"], intr["fl_y"], intr["cx"], intr["cy"], intr.get("w"), intr.get("h"))
    cam = attrs.get("camera_intrinsics")
    if isinstance(cam, dict) and all(key in cam for key in ("fx", "fy", "cx", "cy")):
        return scaled(cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam.get("width"), cam.get("height"))
    return None


def annotation_end_rule(embodiment: str, cfg: EgoverseConfig) -> str:
    """The vendor's end_idx convention (`annotation_end_by_vendor`), else the configured default."""
    vendor = str(embodiment).lower().split("_", 1)[0]
    return cfg.annotation_end_by_vendor.get(vendor, cfg.annotation_end)


def _decode(blob: bytes, frame: int, size: tuple[int, int]) -> tuple[np.ndarray, str]:
    image = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ImageDecodeError(f"{IMAGE_KEY!r} frame {frame}: JPEG bytes do not decode")
    if image.shape[:2] != size:
        raise ImageDecodeError(
            f"{IMAGE_KEY!r} frame {frame}: image is {image.shape[1]}x{image.shape[0]}, frame 0 is {size[1]}x{size[0]}"
        )
    return image, "bgr24"


def _encode_front(images, path: Path, n: int, size: tuple[int, int], fps: int, codec: str, dest: Path) -> None:
    """Stream the first n JPEGs into dest: blocks of blobs are read, decoded on the encoder thread."""
    enc = StreamEncoder(dest, size[1], size[0], fps, codec_by_name(codec), queue_size=32, threads=cores_per_task())
    try:
        for start in range(0, n, READ_BLOCK):
            block = _read(images, IMAGE_KEY, slice(start, min(n, start + READ_BLOCK)), path)
            for i, blob in enumerate(block):
                enc.write_deferred(partial(_decode, bytes(blob), start + i, size))
        enc.close()
    except BaseException:
        enc.abort()
        raise


def _spans(members: dict, path: Path, n: int, end_rule: str, label: str) -> list[dict]:
    if "annotations" not in members:
        return []
    out = []
    annotations = members["annotations"]
    for i, raw in enumerate(_read(annotations, "annotations", slice(0, annotations.shape[0]), path)):
        try:
            entry = json.loads(bytes(raw))
            text, start, end = str(entry["text"]), int(entry["start_idx"]), int(entry["end_idx"])
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("%s: annotation %d dropped: not an annotation_v1 object (%s)", label, i, exc)
            continue
        if end_rule == "inclusive":
            end += 1
        if not (0 <= start < end <= n):
            log.warning(
                "%s: annotation %d %r dropped: span [%d, %d) is outside the episode's %d frames",
                label,
                i,
                text,
                start,
                end,
                n,
            )
            continue
        out.append({"start": start, "end": end, "text": text, "skill": None})
    return out


def convert(job: EgoverseJob) -> Outcome:
    """One Zarr episode (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    cfg = job.config
    path = Path(job.input_path)
    ws = Workspace(job.workspace)
    digest = content_hash(path)
    if job.unchanged(ws, digest):
        return Outcome("skipped")
    attrs, members, n, fps = _open_episode(path)
    arms = embodiment_arms(attrs["embodiment"])

    state = np.zeros((n, schemas.STATE_DIM))
    mask = np.zeros((n, schemas.STATE_DIM), dtype=bool)
    raw: dict[str, pa.Array] = {}
    for side, block in (("left", schemas.LEFT_EE_SLICE), ("right", schemas.RIGHT_EE_SLICE)):
        pose, tracked = _hand(members, path, n, side, required=side in arms, cfg=cfg, raw=raw)
        state[:, block], mask[:, block] = pose, tracked[:, None]
    head_rows = _array(members, path, "obs_head_pose", n, 7, required=False)  # Scale-style data has none
    no_head = head_rows is None
    head, head_ok = _untracked(n) if no_head else _poses(head_rows, "obs_head_pose", cfg.sentinel_threshold)
    state[:, schemas.CAMERA_SLICE], mask[:, schemas.CAMERA_SLICE] = head, head_ok[:, None]
    stamps = _array(members, path, "obs_rgb_timestamps_ns", n, required=False)
    stamp_ns = stamps.reshape(n, -1)[:, 0].astype(np.int64) if stamps is not None else np.zeros(n, dtype=np.int64)
    raw["egoverse.rgb_timestamp_ns"] = pa.array(stamp_ns)

    images, size = _front_images(members, path, n)
    intr = _intrinsics(attrs, size)
    camera_pose, camera_valid = _camera_target(head, head_ok, intr, size)
    if not camera_valid.any():  # curation finds no clip in such an episode: say why
        why = _no_camera_why(head_rows, head_ok, attrs)
        log.warning("%s: the camera pose is invalid on every frame: %s", path, why)

    spans = _spans(members, path, n, annotation_end_rule(attrs["embodiment"], cfg), str(path))
    arrays = human_episode_arrays(state, mask, camera_pose, camera_valid, spans, raw)
    camera = _front_camera(path, intr, partial(_encode_front, images, path, n, size, fps, cfg.codec))
    scene = "; ".join(f"{k}: {attrs[k]}" for k in SCENE_ATTRS if attrs.get(k))
    meta = EpisodeMeta(
        action_next_frame_dims=list(range(schemas.STATE_DIM)),  # humans: action = the next frame's poses
        episode_id=job.episode_id,
        source=SOURCE,
        embodiment="human",
        robot_type=f"human_{'bimanual' if len(arms) == 2 else arms[0] + '_arm'}",
        fps=fps,
        task=str(attrs.get("task_description") or attrs.get("task_name") or ""),
        reference_frame=cfg.reference_frame,
        input_path=str(path),
        content_hash=digest,
        converter_version=CONVERTER_VERSION,
        licence=cfg.licence,
        subtasks=spans,
        scene_text=scene,
        start_time_ns=int(stamp_ns[0]),
    )
    return Outcome("ingested", write_episode(ws, meta, arrays, [camera], FRAME_SCHEMA))


def _open_episode(path: Path) -> tuple[dict, dict, int, int]:
    """(root attrs, arrays by name, total frames, fps) of the group, its frame count checked against
    the arrays' stored shapes (metadata only) before any frame-sized array is allocated."""
    try:
        with warnings.catch_warnings():  # VariableLengthBytes is flagged as "not yet in the v3 spec"
            warnings.simplefilter("ignore", UnstableSpecificationWarning)
            group = zarr.open_group(str(path), mode="r")
        attrs = dict(group.attrs)
    except Exception as exc:  # zarr raises several kinds for a missing or broken zarr.json
        raise ZarrLayoutError(f"not a readable Zarr v3 group: {type(exc).__name__}: {exc}") from exc
    for key in ("total_frames", "fps", "embodiment"):
        if key not in attrs:
            raise ZarrLayoutError(f"missing root attr {key!r}")
    try:
        n, fps = int(attrs["total_frames"]), int(attrs["fps"])
    except (TypeError, ValueError) as exc:
        raise ZarrLayoutError(f"attrs.total_frames / attrs.fps must be whole numbers ({exc})") from exc
    if n < 2:
        raise ZarrLayoutError(f"attrs.total_frames is {n}")
    if fps < 1:
        raise ZarrLayoutError(f"attrs.fps is {fps}, expected a positive frame rate")
    members = _members(group, path)
    stored = max((a.shape[0] for a in members.values() if a.shape), default=0)
    if n > stored:
        raise ZarrLayoutError(
            f"attrs.total_frames is {n} but the group holds only {stored} frames (stored array length)"
        )
    return attrs, members, n, fps


def _hand(
    members: dict, path: Path, n: int, side: str, *, required: bool, cfg: EgoverseConfig, raw: dict[str, pa.Array]
) -> tuple[np.ndarray, np.ndarray]:
    """One side's configured hand pose and tracked mask; its other pose, keypoints and tracked flags go
    into `raw` as `egoverse.<side>.*` columns."""
    other = "palm" if cfg.hand_pose == "wrist" else "wrist"
    key = f"{side}.{HAND_KEYS[cfg.hand_pose]}"
    rows = _array(members, path, key, n, 7, required=required)
    pose, tracked = _poses(rows, key, cfg.sentinel_threshold) if rows is not None else _untracked(n)
    other_rows = _array(members, path, f"{side}.{HAND_KEYS[other]}", n, 7, required=False)
    other_pose = (
        _poses(other_rows, f"{side}.{HAND_KEYS[other]}", cfg.sentinel_threshold)[0]
        if other_rows is not None
        else np.zeros((n, 7))
    )
    keypoints = _array(members, path, f"{side}.obs_keypoints", n, 63, required=False)
    raw[f"egoverse.{side}.other_hand_pose"] = fixed_list(other_pose)
    raw[f"egoverse.{side}.keypoints"] = fixed_list(
        np.where(tracked[:, None], keypoints, np.nan) if keypoints is not None else np.full((n, 63), np.nan)
    )
    raw[f"egoverse.{side}.tracked"] = pa.array(tracked)
    return pose, tracked


def _front_camera(path: Path, intr: tuple[float, float, float, float] | None, produce: Callable) -> CameraFile:
    """The front camera: its frames encoded by `produce`, its pinhole intrinsics where attrs give them."""
    return CameraFile(
        role="front",
        label=f"{path}/{IMAGE_KEY}",
        produce=produce,
        fx=intr[0] if intr else None,
        fy=intr[1] if intr else None,
        cx=intr[2] if intr else None,
        cy=intr[3] if intr else None,
        distortion_model="pinhole" if intr else "",
    )


def _untracked(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero poses, tracked nowhere: a pose array the episode does not have."""
    return np.zeros((n, 7)), np.zeros(n, dtype=bool)


def _front_images(members: dict, path: Path, n: int) -> tuple[zarr.Array, tuple[int, int]]:
    """The JPEG array and the (H, W) of its frame 0, which every frame must share."""
    if IMAGE_KEY not in members:
        raise ZarrLayoutError(f"missing array {IMAGE_KEY!r}")
    images = members[IMAGE_KEY]
    if images.shape[0] < n:
        raise ZarrLayoutError(f"attrs.total_frames is {n} but {IMAGE_KEY!r} holds only {images.shape[0]} frames")
    first = cv2.imdecode(
        np.frombuffer(bytes(_read(images, IMAGE_KEY, slice(0, 1), path)[0]), dtype=np.uint8), cv2.IMREAD_COLOR
    )
    if first is None:
        raise ImageDecodeError(f"{IMAGE_KEY!r} frame 0: JPEG bytes do not decode")
    return images, first.shape[:2]


def _camera_target(
    head: np.ndarray, head_ok: np.ndarray, intr: tuple[float, float, float, float] | None, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """The 9-D camera pose (head pose + fov_y, fov_x) and where it is valid: nowhere without intrinsics."""
    camera_pose = np.zeros((len(head), schemas.CAMERA_POSE_DIM))
    camera_pose[:, :7] = head
    camera_valid = head_ok.copy()
    if intr is None:
        camera_valid[:] = False  # no fov without intrinsics
    else:
        fx, fy = intr[0], intr[1]
        camera_pose[:, 7:] = fov_yx(size[0], size[1], fy, fx)
    return camera_pose, camera_valid


def _no_camera_why(head_rows: np.ndarray | None, head_ok: np.ndarray, attrs: dict) -> str:
    if head_rows is None:
        return "it has no obs_head_pose array"
    if not head_ok.any():
        return "obs_head_pose is not tracked on any frame"
    return (
        "attrs hold no intrinsics this converter reads (intrinsics.front_1, intrinsics "
        f"{{w, h, fl_x, fl_y, cx, cy}} or camera_intrinsics {{fx, fy, cx, cy}}; attrs are {sorted(attrs)})"
    )
