"""Arrow schemas of the workspace tables (ARCHITECTURE.md §3).

`FRAME` is the required core of every frame table; a converter may append source-specific columns
(for AMP: raw joint feedback and commands) with `frame_schema_with`.
"""

import pyarrow as pa

from schemas.layout import CAMERA_POSE_DIM, CAMERA_ROLES, STATE_DIM


def _vec(n: int, kind: pa.DataType = pa.float32()) -> pa.DataType:
    return pa.list_(kind, n)


SUBTASK = pa.struct([("start", pa.int32()), ("end", pa.int32()), ("text", pa.string()), ("skill", pa.string())])
"""A subtask span over frame indices; `end` is exclusive. `skill` is the source's skill label, if any."""

TAG_REASON = pa.struct([("tag", pa.string()), ("reason", pa.string())])
"""Why a tag was given: matched lexicon words and their field, "implied by <tag>", or a similarity."""

CLIP = pa.struct(
    [
        ("start", pa.int32()),
        ("end", pa.int32()),  # exclusive
        ("camera_valid_fraction", pa.float64()),
        ("max_camera_position_jump_m", pa.float64()),  # largest step between consecutive valid frames
        ("max_camera_rotation_jump_rad", pa.float64()),
        ("wrist_coverage", pa.float64()),  # frames with a left or right wrist/end-effector pose
        ("action_coverage", pa.float64()),  # frames with any supervised action dimension
        ("has_subtask_text", pa.bool_()),  # a subtask span with text overlaps the clip
    ]
)
"""A trainable stretch of an episode (transforms/quality.py): for humans a run of valid camera poses
at least one training window long, for robots the whole episode when it has actions."""

CAMERA = pa.struct(
    [
        ("role", pa.string()),
        ("topic", pa.string()),
        ("media_path", pa.string()),  # relative to the workspace root
        ("codec", pa.string()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("fx", pa.float64()),
        ("fy", pa.float64()),
        ("cx", pa.float64()),
        ("cy", pa.float64()),
        ("distortion_model", pa.string()),
        ("distortion", pa.list_(pa.float64())),
        ("frame_count", pa.int64()),
        ("source_frame_count", pa.int64()),
        ("dropped_frames", pa.int64()),  # grid ticks with no source frame within tolerance
        ("source_missing_frames", pa.int64()),  # frames the camera skipped at its own rate (gaps)
        # Measured when the mp4 enters the workspace (core.video.media_facts), so export decodes nothing:
        ("media_bytes", pa.int64()),  # file size then; a different size now means the file changed
        ("timestamps_on_grid", pa.bool_()),  # frame k at k/fps from 0: linkable into a shard as it is
        # [3 × 256] RGB pixel counts of the sampled frames (≤ 6 × 160×120 per level: int32 holds them; a
        # catalog written with int64 reads cast). Most of a catalog row: 3 cameras × 3 kB.
        ("image_histogram", pa.list_(pa.int32())),
        ("image_histogram_frames", pa.int32()),  # how many frames were sampled
        # sha256 of the file then: what export records for a video it links, so it reads no video byte,
        # and `--check` catches an edit made since ingest. Last, so that a catalog written before it
        # gains it as a new field (null in its old rows, core.catalog).
        ("media_sha256", pa.string()),
    ]
)

EPISODE = pa.schema(
    [
        ("episode_id", pa.string()),
        ("source", pa.string()),
        ("embodiment", pa.string()),  # "human" | "robot"
        ("robot_type", pa.string()),
        ("fps", pa.int32()),
        ("frame_count", pa.int64()),
        ("duration_s", pa.float64()),
        ("start_time_ns", pa.int64()),  # absolute source time of frame 0
        ("task", pa.string()),
        ("subtasks", pa.list_(SUBTASK)),
        ("scene_text", pa.string()),
        ("scene_tags", pa.list_(pa.string())),
        ("activity_tags", pa.list_(pa.string())),
        ("tag_reasons", pa.list_(TAG_REASON)),
        ("tagger", pa.string()),  # lexicon signature + model the tags were made with (curate re-tags on change)
        ("reference_frame", pa.string()),
        # Action dims that are "the state at the next frame" (not a command): an fps change must
        # recompute them from the kept frames instead of keeping a 1-source-frame look-ahead.
        ("action_next_frame_dims", pa.list_(pa.int32())),
        ("cameras", pa.list_(CAMERA)),
        ("camera_pose_valid_fraction", pa.float64()),
        ("sync_error_max_ms", pa.float64()),
        ("sync_error_mean_ms", pa.float64()),
        ("dropped_frames", pa.int64()),
        ("max_position_jump_m", pa.float64()),
        ("max_rotation_jump_rad", pa.float64()),
        # Curation quality figures (transforms/quality.py), from the frame arrays at ingest.
        ("max_camera_position_jump_m", pa.float64()),
        ("max_camera_rotation_jump_rad", pa.float64()),
        ("longest_valid_run", pa.int64()),  # frames of the longest run of valid camera poses
        ("wrist_coverage", pa.float64()),
        ("has_task_text", pa.bool_()),
        ("has_subtask_text", pa.bool_()),
        ("has_action", pa.bool_()),
        ("clip_min_frames", pa.int32()),  # training-window length the clips were cut for
        ("clips", pa.list_(CLIP)),
        ("frames_path", pa.string()),  # relative to the workspace root
        ("input_path", pa.string()),
        ("content_hash", pa.string()),
        ("converter_version", pa.string()),
        ("licence", pa.string()),
        ("ingested_at", pa.timestamp("s", tz="UTC")),
    ]
)

FAILURE = pa.schema(
    [
        ("source", pa.string()),
        ("input_path", pa.string()),
        ("episode_id", pa.string()),
        ("stage", pa.string()),
        ("error", pa.string()),  # exception class name
        ("reason", pa.string()),  # message a person can act on
        ("failed_at", pa.timestamp("s", tz="UTC")),
    ]
)


SELECTION = pa.schema(
    [
        ("episode_id", pa.string()),
        ("clip_start", pa.int32()),  # first frame of the clip (null = 0)
        ("clip_end", pa.int32()),  # exclusive end (null = the episode's end)
        ("priority", pa.float64()),  # higher = more wanted (semantic priority of curation)
        ("reasons", pa.list_(pa.string())),  # why it was selected, for people
    ]
)
"""`selections/<name>.parquet`: what `curate` chose and `export --selection NAME` exports."""


def camera_frame_columns(role: str) -> list[pa.Field]:
    """Per camera: which media frame holds this synchronized frame, and how well it matched."""
    return [
        pa.field(f"{role}.video_frame", pa.int32()),  # frame index inside media/<...>/<role>.mp4
        pa.field(f"{role}.sync_error_ns", pa.int64()),  # |grid time - source image time|
        pa.field(f"{role}.dropped", pa.bool_()),  # no source image within tolerance: nearest one repeated
    ]


FRAME = pa.schema(
    [
        ("episode_id", pa.string()),
        ("frame_index", pa.int32()),
        ("timestamp", pa.int64()),  # ns from episode start, on the fps grid
        ("state", _vec(STATE_DIM)),
        ("state_mask", _vec(STATE_DIM, pa.bool_())),
        ("action", _vec(STATE_DIM)),
        ("action_mask", _vec(STATE_DIM, pa.bool_())),
        ("camera_pose", _vec(CAMERA_POSE_DIM)),
        ("camera_pose_valid", pa.bool_()),
        ("base_velocity", _vec(2)),
        ("base_velocity_valid", pa.bool_()),
        ("subtask_index", pa.int32()),  # index into the episode's subtasks, -1 outside any span
        *(f for role in CAMERA_ROLES for f in camera_frame_columns(role)),
    ]
)


def frame_schema_with(extra: list[pa.Field]) -> pa.Schema:
    """The core frame schema followed by a converter's own columns."""
    clash = {f.name for f in extra} & set(FRAME.names)
    if clash:
        raise ValueError(f"extra frame columns clash with the core schema: {sorted(clash)}")
    return pa.schema([*FRAME, *extra])
