"""EgoVerse sample episodes in the published Zarr v3 layout, written with `zarr` (v3) and real JPEGs.

One `<episode_hash>.zarr` group per episode (ego_formats.md §1.2): `images.front_1` JPEG blobs
(VariableLengthBytes, chunk (1,)), `obs_head_pose`, `{left,right}.obs_wrist_pose`,
`{left,right}.obs_ee_pose` (xyz + **wxyz**), `{left,right}.obs_keypoints` (21×3 MANO order, flat),
`obs_rgb_timestamps_ns`, `annotations` (annotation_v1 JSON), root attrs. The time axis is padded to a
multiple of 100 (zeros; images repeat the last JPEG) and `total_frames` is authoritative. Tracking
dropouts use both conventions seen in the wild: the 1e9 sentinel (Aria) and all-zero rows (Mecka).
Poses follow known functions of the frame index (`head_pose`, `hand_pose`) so tests can compare.
"""

import json
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import zarr
from scipy.spatial.transform import Rotation
from zarr.core.dtype import VariableLengthBytes
from zarr.errors import UnstableSpecificationWarning

from samples.amp import SceneRenderer

PAD = 100  # EgoVerse's writer pads the time axis to a multiple of its 100-frame chunks
SENTINEL = 1e9
INTRINSICS = [[266.5, 0.0, 160.0, 0.0], [0.0, 266.5, 120.0, 0.0], [0.0, 0.0, 1.0, 0.0]]  # 3x4 [K|0]
FAULTS = (
    "non_unit_quaternion",  # a tracked head row with a scaled quaternion
    "zero_quaternion",  # a tracked head row whose quaternion is all zeros
    "total_frames_too_large",
    "declares_3m_frames",  # attrs.total_frames = 3,000,000 over a few dozen stored frames
    "corrupt_jpeg",
    "span_outside",  # one annotation ends past the episode: dropped with a warning
    "no_head_pose",  # Scale-style: no obs_head_pose at all
)  # plus "missing:<array key>"


def head_pose(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Head (camera) position [N, 3] and xyzw quaternion [N, 4] in the world at frames k."""
    t = np.asarray(k, dtype=np.float64) / 30
    pos = np.stack([0.3 * np.sin(0.4 * t), 1.6 + 0.05 * np.cos(0.7 * t), 0.2 * t], axis=1)
    rot = Rotation.from_rotvec(np.stack([0.4 + 0.2 * np.sin(0.5 * t), 0.3 * np.cos(0.3 * t), 2.5 + 0.1 * t], axis=1))
    return pos, rot.as_quat()


def hand_pose(side: str, kind: str, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrist or palm position and xyzw quaternion of `side` at frames k."""
    t = np.asarray(k, dtype=np.float64) / 30
    s = 1.0 if side == "left" else -1.0
    off = 0.04 if kind == "palm" else 0.0
    pos = np.stack([0.2 * s + 0.05 * np.sin(t), 1.2 + 0.05 * np.cos(1.3 * t) + off, 0.4 + 0.2 * t], axis=1)
    rot = Rotation.from_rotvec(np.stack([s * 0.8 * np.sin(0.6 * t), 1.0 + 0.3 * np.cos(t) + off, s * 0.2 * t], axis=1))
    return pos, rot.as_quat()


def xyz_wxyz(pos: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """EgoVerse's on-disk row: [tx, ty, tz, qw, qx, qy, qz]."""
    return np.concatenate([pos, quat_xyzw[:, [3, 0, 1, 2]]], axis=1)


@dataclass(frozen=True)
class EpisodeSpec:
    episode_hash: str
    frames: int = 137
    embodiment: str = "human_bimanual"
    width: int = 320
    height: int = 240
    sentinel_frames: tuple[int, int] = (20, 31)  # left hand lost: 1e9 rows (Aria style)
    zero_frames: tuple[int, int] = (50, 61)  # right hand lost: all-zero rows (Mecka style)
    faults: tuple[str, ...] = ()
    annotations: tuple[tuple[str, int, int], ...] = (
        ("reach for the shirt", 0, 40),
        ("fold the left sleeve", 30, 90),  # overlaps the first
        ("fold in half", 90, 137),  # touches total_frames
    )
    scene: dict | None = None


def _padded(values: np.ndarray, length: int) -> np.ndarray:
    out = np.zeros((length, *values.shape[1:]), dtype=values.dtype)
    out[: len(values)] = values
    return out


def write_sample_episode(root: str | Path, spec: EpisodeSpec) -> Path:
    with warnings.catch_warnings():
        # EgoVerse stores JPEGs as VariableLengthBytes, which zarr flags as not yet in the v3 spec.
        warnings.simplefilter("ignore", UnstableSpecificationWarning)
        return _write_sample_episode(Path(root), spec)


def _write_sample_episode(root: Path, spec: EpisodeSpec) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{spec.episode_hash}.zarr"
    n = spec.frames
    padded = -(-n // PAD) * PAD
    faults = set(spec.faults)
    missing = {f.split(":", 1)[1] for f in faults if f.startswith("missing:")}
    k = np.arange(n)
    g = zarr.open_group(str(path), mode="w", zarr_format=3)

    def numeric(key: str, values: np.ndarray) -> None:
        if key in missing:
            return
        full = _padded(values.astype(np.float64), padded)
        arr = g.create_array(key, shape=full.shape, chunks=(PAD, *full.shape[1:]), shards=full.shape, dtype="float64")
        arr[:] = full

    blobs = _jpeg_blobs(spec, padded)
    if "images.front_1" not in missing:
        images = g.create_array("images.front_1", shape=(padded,), chunks=(1,), dtype=VariableLengthBytes())
        images[:] = np.array(blobs, dtype=object)

    head = xyz_wxyz(*head_pose(k))
    if "non_unit_quaternion" in faults:
        head[40, 3:] *= 1.3
    if "zero_quaternion" in faults:
        head[41, 3:] = 0.0
    if "no_head_pose" not in faults:
        numeric("obs_head_pose", head)
    for side in ("left", "right"):
        for kind, key in (("wrist", "obs_wrist_pose"), ("palm", "obs_ee_pose")):
            rows = xyz_wxyz(*hand_pose(side, kind, k))
            if side == "left":
                rows[slice(*spec.sentinel_frames)] = SENTINEL
            else:
                rows[slice(*spec.zero_frames)] = 0.0
            numeric(f"{side}.{key}", rows)
        keypoints = np.repeat(hand_pose(side, "wrist", k)[0], 21, axis=1) + np.tile(
            np.linspace(0, 0.1, 21).repeat(3), (n, 1)
        )
        numeric(f"{side}.obs_keypoints", keypoints)
    numeric("obs_rgb_timestamps_ns", (1_768_000_000 * 10**9 + k * (10**9 // 30)).astype(np.float64)[:, None])

    _write_annotations(g, spec)
    g.attrs.update(_attrs(spec, padded))
    return path


def _jpeg_blobs(spec: EpisodeSpec, padded: int) -> list[bytes]:
    """The rendered frames as JPEGs, the last one repeated into the padding."""
    renderer = SceneRenderer(zlib.crc32(spec.episode_hash.encode()) % 1000, spec.width, spec.height)
    blobs = []
    for i in range(spec.frames):
        ok, jpg = cv2.imencode(
            ".jpg", cv2.cvtColor(renderer.frame(i / 30, i), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85]
        )
        blobs.append(jpg.tobytes())
    if "corrupt_jpeg" in spec.faults:
        blobs[10] = blobs[10][:200]
    blobs += [blobs[-1]] * (padded - spec.frames)  # the writer repeats the last JPEG into the padding
    return blobs


def _write_annotations(g: zarr.Group, spec: EpisodeSpec) -> None:
    """The annotation_v1 spans ({text, start_idx, end_idx} JSON) as a VariableLengthBytes array."""
    spans = [{"text": t, "start_idx": s, "end_idx": e} for t, s, e in spec.annotations]
    if "span_outside" in spec.faults:
        spans.append({"text": "walk away", "start_idx": spec.frames - 5, "end_idx": spec.frames + 40})
    ann = g.create_array("annotations", shape=(len(spans),), chunks=(max(1, len(spans)),), dtype=VariableLengthBytes())
    if spans:
        ann[:] = np.array([json.dumps(s).encode() for s in spans], dtype=object)


def _attrs(spec: EpisodeSpec, padded: int) -> dict:
    """The root attrs an EgoVerse writer stores (embodiment, frame count, fps, intrinsics, features)."""
    attrs = {
        "embodiment": spec.embodiment,
        "total_frames": 3_000_000
        if "declares_3m_frames" in spec.faults
        else padded + 50
        if "total_frames_too_large" in spec.faults
        else spec.frames,
        "fps": 30,
        "task_name": "fold_clothes",
        "task_description": "Fold the shirt on the table into a square.",
        "intrinsics": {"front_1": INTRINSICS},
        "extrinsics": None,
        "features": {
            "images.front_1": {
                "dtype": "jpeg",
                "shape": [spec.height, spec.width, 3],
                "names": ["height", "width", "channel"],
            },
            "annotations": {"dtype": "json", "format": "annotation_v1"},
        },
        **(spec.scene or {}),
    }
    return attrs


def write_demo(out: Path) -> tuple[Path, list[str], str]:
    """The demo's EgoVerse (Zarr v3) episodes under `out/egoverse`."""
    root = out / "egoverse"
    write_sample_episode(root, EpisodeSpec("2026-03-15-14-22-10-000000", width=320, height=240))
    scene = {"scene_desc": "home kitchen counter"}
    write_sample_episode(
        root, EpisodeSpec("2026-03-15-14-30-00-000000", embodiment="aria_bimanual", width=320, height=240, scene=scene)
    )
    return root, [], f"sample EgoVerse episodes (Zarr v3) in {root}"
