"""Aria MPS outputs in their documented CSV layout, for tests: `closed_loop_trajectory.csv`,
`hand_tracking_results.csv` and `wrist_and_palm_poses.csv`, with the column names and order MPS
writes (projectaria_tools docs "MPS output"; checked against the real MPS sample files in
`../shared/real-data/aria/gen1/mps_sample/`). MPS itself is a cloud service, so these are written as
text; projectaria_tools' own readers read them back in the tests.

No VRS is written: no public writer produces Aria's VRS layout (its DataLayouts and device
calibration) from Python, so the tests pair these files with the real AEA `recording.vrs`, and the
demo has no Aria data (`HAS_DEMO`).
"""

from pathlib import Path

import numpy as np

HAS_DEMO = False  # the demo skips this source: no VRS can be written here (see above)
GRAPH_UID = "00000000-0000-0000-0000-00000000a51a"

TRAJECTORY_COLUMNS = [
    "graph_uid",
    "tracking_timestamp_us",
    "utc_timestamp_ns",
    *(f"t{a}_world_device" for a in "xyz"),
    *(f"q{a}_world_device" for a in "xyzw"),
    *(f"device_linear_velocity_{a}_device" for a in "xyz"),
    *(f"angular_velocity_{a}_device" for a in "xyz"),
    *(f"gravity_{a}_world" for a in "xyz"),
    "quality_score",
]


def write_trajectory(path: Path, stamps_us: np.ndarray, poses: np.ndarray, graph_uid: str = GRAPH_UID) -> Path:
    """closed_loop_trajectory.csv: one row per pose [x, y, z, qx, qy, qz, qw] (T_world_device)."""
    lines = [",".join(TRAJECTORY_COLUMNS)]
    for stamp, pose in zip(np.asarray(stamps_us, dtype=np.int64), np.asarray(poses, dtype=np.float64)):
        values = [f"{v:.9f}" for v in pose] + ["0.0"] * 6 + ["0.0", "0.0", "-9.81", "1.0"]
        lines.append(",".join([graph_uid, str(int(stamp)), "-1", *values]))
    return _write(path, lines)


def hand_tracking_columns() -> list[str]:
    columns = ["tracking_timestamp_us"]
    for side in ("left", "right"):
        columns.append(f"{side}_tracking_confidence")
        columns += [f"t{a}_{side}_landmark_{i}_device" for i in range(21) for a in "xyz"]
    for side in ("left", "right"):
        columns += [f"t{a}_{side}_device_wrist" for a in "xyz"] + [f"q{a}_{side}_device_wrist" for a in "xyzw"]
    for side in ("left", "right"):
        columns += [f"n{a}_{side}_{part}_device" for part in ("palm", "wrist") for a in "xyz"]
    return columns


def write_hand_tracking_results(
    path: Path, stamps_us: np.ndarray, wrists: dict[str, np.ndarray], confidence: dict[str, np.ndarray]
) -> Path:
    """hand_tracking_results.csv: per side its confidence (−1 = not tracked, all values 0 then, as MPS
    writes them), 21 landmarks (here all at the wrist), T_device_wrist and the normals."""
    lines = [",".join(hand_tracking_columns())]
    for i, stamp in enumerate(np.asarray(stamps_us, dtype=np.int64)):
        row = [str(int(stamp))]
        tracked = {s: confidence[s][i] >= 0 for s in ("left", "right")}
        for side in ("left", "right"):
            wrist = wrists[side][i] if tracked[side] else np.zeros(7)
            row += [f"{confidence[side][i]:.6f}"] + [f"{v:.9f}" for v in np.tile(wrist[:3], 21)]
        for side in ("left", "right"):
            row += [f"{v:.9f}" for v in (wrists[side][i] if tracked[side] else np.zeros(7))]
        for side in ("left", "right"):
            row += ["0.0", "0.0", "1.0"] * 2 if tracked[side] else ["0.0"] * 6
        lines.append(",".join(row))
    return _write(path, lines)


def _wrist_and_palm_columns() -> list[str]:
    columns = ["tracking_timestamp_us"]
    for side in ("left", "right"):
        columns.append(f"{side}_tracking_confidence")
        columns += [f"t{a}_{side}_{part}_device" for part in ("wrist", "palm") for a in "xyz"]
    return columns


def write_wrist_and_palm_poses(
    path: Path, stamps_us: np.ndarray, wrists: dict[str, np.ndarray], confidence: dict[str, np.ndarray]
) -> Path:
    """wrist_and_palm_poses.csv (MPS v1 columns): per side confidence, wrist and palm positions."""
    lines = [",".join(_wrist_and_palm_columns())]
    for i, stamp in enumerate(np.asarray(stamps_us, dtype=np.int64)):
        row = [str(int(stamp))]
        for side in ("left", "right"):
            tracked = confidence[side][i] >= 0
            wrist = wrists[side][i, :3] if tracked else np.zeros(3)
            palm = wrist + np.array([0.0, 0.0, 0.05]) if tracked else np.zeros(3)
            row += [f"{confidence[side][i]:.6f}", *(f"{v:.9f}" for v in (*wrist, *palm))]
        lines.append(",".join(row))
    return _write(path, lines)


def _write(path: Path, lines: list[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def write_demo(out: Path):
    """No Aria demo data (see HAS_DEMO): the demo skips this source."""
    raise NotImplementedError("no Aria VRS can be written here; the demo skips the aria source (HAS_DEMO)")
