"""Mixture → training samples and balanced batches.

Every shard is read by `trainer.loader.ShardReader` (or, with `loader="lerobot"`, by LeRobot's
`LeRobotDataset`, the reference it is tested against) with `delta_timestamps` built from the
manifest's window spec (front-camera history and camera poses at `history_offsets / fps`, the action
chunk at `0 … K−1 / fps`); LeRobot's `*_is_pad` flags mark positions outside the episode. Windows of
the manifest's `reanchor_groups` (human) are re-anchored with `transforms.window.reanchor_windows`,
state and action are normalized with the manifest's per-source statistics by
`transforms.normalize.normalize`, and batches are drawn with `transforms.balance.BalancedSampler`.
Nothing here re-implements those transforms.

Batches are a pure function of (seed, step): human and robot samples are split exactly by the
manifest's group weights (1:1 → half and half; an odd remainder is drawn by weight), and within a
group each shard is drawn by its manifest weight. A resumed run therefore sees the same batches as an
uninterrupted one without storing any sampler state, whatever the number of loader workers.
"""

import json
import re
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import torch

import schemas
from core.paths import confined
from schemas.manifest import Manifest, ManifestError, ShardEntry, SourceNormalization, read_manifest
from schemas.names import MIXTURE_FILE, image_key, image_role
from trainer.checkpoint import normalization_problem
from trainer.config import LOADERS, SampleSettings, TrainerError
from trainer.loader import ShardReader
from transforms.balance import BalancedSampler
from transforms.normalize import normalize
from transforms.window import Windows, WindowSpec, continuous_windows, earliest_usable, reanchor_windows

WRIST_ROLES = ("left_wrist", "right_wrist")
_F = schemas.EXPORT_FEATURES  # frame-table column -> the shard's LeRobot feature
_ITEM_COLUMNS = tuple(
    _F[c] for c in ("state", "state_mask", "action", "action_mask", "camera_pose", "camera_pose_valid")
) + ("subtask_index",)


@dataclass(frozen=True)
class Mixture:
    """A loaded `mixture.json`: its folder, the manifest, and the window spec it was exported for."""

    root: Path
    manifest: Manifest

    @classmethod
    def load(cls, path: str | Path) -> "Mixture":
        path = Path(path)
        file = path / MIXTURE_FILE if path.is_dir() else path
        try:
            manifest = read_manifest(file)
        except ManifestError as exc:
            raise TrainerError(str(exc)) from exc
        mixture = cls(file.parent, manifest)
        for shard in manifest["shards"]:
            mixture.shard_root(shard)  # every shard inside the export folder, before anything reads one
        return mixture

    @property
    def file(self) -> Path:
        return self.root / MIXTURE_FILE

    def shard_root(self, shard: ShardEntry) -> Path:
        """A shard's folder: its manifest `path`, confined to the mixture's folder (relative, no `..`,
        no link out), so a manifest cannot point training at files outside the export."""
        return confined(self.root, shard["path"], f"{self.file}: shard {shard['name']!r} path")

    @property
    def window(self) -> WindowSpec:
        w = self.manifest["window"]
        return WindowSpec(tuple(int(k) for k in w["history_offsets"]), int(w["chunk_length"]))

    @property
    def history_key(self) -> str:
        return self.manifest["window"].get("history_camera", image_key("front"))

    @property
    def reanchor_groups(self) -> tuple[str, ...]:
        return tuple(self.manifest["window"].get("reanchor_groups", ["human"]))

    def normalization(self, sources: Iterable[str]) -> dict[str, SourceNormalization]:
        have = self.manifest.get("normalization", {})
        missing = sorted(set(sources) - set(have)) if isinstance(have, dict) else sorted(set(sources))
        if missing:
            raise TrainerError(f"{self.file}: no normalization statistics for source(s) {missing}")
        tables = {s: have[s] for s in sorted(set(sources))}
        problem = normalization_problem(tables, "normalization")
        if problem:
            raise TrainerError(f"{self.file}: {problem}")
        return tables

    def shard_of_episode(self, episode_id: str) -> tuple[ShardEntry, int]:
        """The shard holding `episode_id` and the episode's index inside that shard."""
        for shard in self.manifest["shards"]:
            ids = shard.get("episode_ids", [])
            if episode_id in ids:
                return shard, ids.index(episode_id)
        known = [e for s in self.manifest["shards"] for e in s.get("episode_ids", [])]
        raise TrainerError(f"episode {episode_id!r} is in no shard of {self.file} (it has {known})")


def _number(value: object, kind: type | tuple[type, ...] = (int, float)) -> bool:
    return isinstance(value, kind) and not isinstance(value, bool) and bool(np.isfinite(value))


def select_shards(
    mixture: Mixture, sources: tuple[str, ...] | None, groups: tuple[str, ...], preset: str
) -> list[ShardEntry]:
    """The manifest's shards a preset trains on: those of `sources` (None = all), with every group in
    `groups` present (a preset that co-trains human and robot data needs both)."""
    shards = [s for s in mixture.manifest["shards"] if sources is None or s["source"] in sources]
    manifest = mixture.file
    if not shards:
        have = sorted({s["source"] for s in mixture.manifest["shards"]})
        raise TrainerError(
            f"--preset {preset} trains on {', '.join(sources or ())} shards, but {manifest} has none "
            f"(its sources: {', '.join(have) or 'none'})"
        )
    for group in groups:
        if not any(s["group"] == group for s in shards):
            raise TrainerError(f"--preset {preset} needs {group} shards, but {manifest} has none")
    for s in shards:
        info = mixture.shard_root(s) / "meta" / "info.json"
        if not info.exists():
            raise TrainerError(
                f"shard {s['name']}: {info.parent.parent} is not a LeRobot dataset (meta/info.json missing)"
            )
        try:
            meta = json.loads(info.read_text())
            features, version = meta.get("features", {}), meta.get("codebase_version")
        except (OSError, ValueError, AttributeError) as exc:
            raise TrainerError(f"shard {s['name']}: {info} is not a readable LeRobot info.json ({exc})") from exc
        if version != "v3.0":
            raise TrainerError(
                f"shard {s['name']}: is a LeRobot {version} dataset; the bundled trainer reads v3.0 "
                "(export again without --format v2.1, or convert it with LeRobot's convert_dataset_v21_to_v30)"
            )
        missing = [key for key in _F.values() if key not in features]
        if missing:
            raise TrainerError(
                f"shard {s['name']}: has no {', '.join(missing)} (exported by an older activescale?); "
                "export the workspace again"
            )
        if mixture.history_key not in s.get("cameras", []):
            raise TrainerError(
                f"shard {s['name']}: has no {mixture.history_key}, the camera the window's history is taken from"
            )
    return shards


def subtask_vocabulary(mixture: Mixture, shards: list[ShardEntry]) -> tuple[str, ...]:
    """The sorted subtask texts of the human shards: the classes the subtask head predicts (only
    human samples supervise it, per the recipe's L_subtask^H)."""
    texts: set[str] = set()
    for s in shards:
        if s["group"] == "human":
            texts.update(_shard_subtasks(mixture.shard_root(s)).values())
    return tuple(sorted(texts))


def _shard_subtasks(shard_root: Path) -> dict[int, str]:
    path = shard_root / "meta" / "subtasks.parquet"
    if not path.exists():
        return {}
    table = pq.read_table(path).to_pydict()
    return {int(i): str(t) for i, t in zip(table["subtask_index"], table["subtask"])}


def hash_words(text: str, length: int, buckets: int) -> np.ndarray:
    """A tiny stable tokenizer: lower-cased words hashed (crc32, not Python's salted hash) into
    ids 1…buckets, cut or zero-padded to `length` (0 = padding)."""
    ids = np.zeros(length, dtype=np.int64)
    words = re.findall(r"[a-z0-9']+", (text or "").lower())[:length]
    for k, word in enumerate(words):
        ids[k] = zlib.crc32(word.encode()) % buckets + 1
    return ids


def derived_seed(*parts: int) -> int:
    """One 32-bit seed from a tuple of integers (seed, step, stream …), stable across runs."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def clip_weighting(shard: ShardEntry) -> dict[str, list[int] | list[float]]:
    """The `clip_frames` and `clip_priority` of a shard whose manifest entry carries curate's
    `clip_priority` (one per exported clip, aligned with `clips`, laid out in order; each clip's rows
    are `clip_frames`, or in an older export the [start, end) span), for
    `transforms.balance.BalancedSampler`; {} where it carries none or where one is null. All 0: the
    shard's clips are never drawn (`BalancedBatches` leaves it out)."""
    priority, clips = shard.get("clip_priority"), shard.get("clips")
    if priority is None or any(p is None for p in priority if isinstance(priority, list)):
        return {}
    name = shard["name"]
    if not isinstance(priority, list) or not all(_number(p) and p >= 0 for p in priority):
        raise TrainerError(f"shard {name}: clip_priority is not a list of non-negative numbers")
    rows = shard.get("clip_frames")
    if isinstance(rows, list) and all(_number(n) for n in rows):
        lengths = [int(n) for n in rows]
    else:  # an export before clip_frames: its spans are its rows unless it lowered the fps
        lengths = [int(c[1]) - int(c[0]) for c in clips] if isinstance(clips, list) else []
    if len(lengths) != len(priority) or sum(lengths) != int(shard["frames"]) or min(lengths, default=1) < 1:
        raise TrainerError(
            f"shard {name}: clip_priority has {len(priority)} entries, clips {len(lengths)} of {sum(lengths)} frames "
            f"(the shard has {shard['frames']}): they do not describe the shard's clips"
        )
    return {"clip_frames": lengths, "clip_priority": [float(p) for p in priority]}


class BalancedBatches:
    """Batches of (shard, frame) keys; batch `step` depends only on (seed, step).

    With `priority_weighting`, a frame of a shard carrying curate's `clip_priority` is drawn in
    proportion to its clip's priority (clip ∝ priority × frames, then a frame uniform in the clip);
    the shard's share of its group stays its manifest weight, and the group split stays exact."""

    def __init__(
        self,
        shards: list[ShardEntry],
        batch_size: int,
        seed: int,
        group_weights: dict[str, float] | None = None,
        priority_weighting: bool = True,
    ):
        if batch_size < 1:
            raise TrainerError(f"--batch-size must be at least 1, got {batch_size}")
        self.batch_size, self.seed = batch_size, seed
        self.groups = sorted({s["group"] for s in shards})
        raw = np.array([float((group_weights or {}).get(g, 1.0)) for g in self.groups])
        if raw.sum() <= 0:
            raise TrainerError(f"group weights {group_weights} give no mass to the groups {self.groups}")
        self.group_weights = raw / raw.sum()
        self.members = {g: [i for i, s in enumerate(shards) if s["group"] == g] for g in self.groups}
        # Within a group, a shard's share is its manifest weight (what export computed, or a curated override).
        self.descriptions = [
            {
                "name": s["name"],
                "group": s["group"],
                "frames": int(s["frames"]),
                "source_weight": float(s.get("weight", s["frames"])),
                **(clip_weighting(s) if priority_weighting else {}),
            }
            for s in shards
        ]
        # A shard whose clips all have priority 0 is never drawn: its share goes to its group's others.
        self.left_out = [d["name"] for d in self.descriptions if "clip_priority" in d and not any(d["clip_priority"])]
        for d in self.descriptions:
            if d["name"] in self.left_out:
                d["source_weight"] = 0.0
                del d["clip_priority"], d["clip_frames"]
        for group, members in self.members.items():
            if not any(self.descriptions[i]["source_weight"] > 0 for i in members):
                raise TrainerError(
                    f"every {group} shard's clips have curation priority 0 ({', '.join(self.left_out)}): no "
                    f"{group} sample could be drawn; curate with other --prioritize texts, or train with "
                    "--priority-weighting off"
                )
        self.weighted = [d["name"] for d in self.descriptions if "clip_priority" in d]  # by priority

    def group_counts(self, step: int) -> np.ndarray:
        exact = self.batch_size * self.group_weights
        counts = np.floor(exact).astype(np.int64)
        rest = self.batch_size - int(counts.sum())
        if rest:
            rng = np.random.default_rng(derived_seed(self.seed, step, 0))
            frac = exact - counts
            counts[rng.choice(len(counts), size=rest, replace=False, p=frac / frac.sum())] += 1
        return counts

    def draw(self, step: int) -> list[tuple[int, int]]:
        keys: list[tuple[int, int]] = []
        for g, (group, count) in enumerate(zip(self.groups, self.group_counts(step))):
            if not count:
                continue
            members = self.members[group]
            sampler = BalancedSampler(
                [self.descriptions[i] for i in members], seed=derived_seed(self.seed, step, g + 1)
            )
            shard, frame = sampler.draw(int(count))
            keys += [(members[int(s)], int(f)) for s, f in zip(shard, frame)]
        return keys

    def steps(self, start: int, stop: int, schedule: "Schedule | None" = None):
        """The batch sampler for a DataLoader: this rank's micro-batches of steps start … stop−1."""
        return _StepRange(self, start, stop, schedule or Schedule())


@dataclass(frozen=True)
class Schedule:
    """Which micro-batches a rank draws: `accumulate` per optimizer step, one per rank each time.
    Micro-batch `(step·accumulate + k)·world + rank` is `BalancedBatches.draw` of that number, so each
    holds the exact human:robot split on its own and no two ranks or steps share one (on one process
    without accumulation it is the step number itself)."""

    accumulate: int = 1
    world: int = 1
    rank: int = 0

    def micro_index(self, step: int, k: int) -> int:
        return (step * self.accumulate + k) * self.world + self.rank


@dataclass
class _StepRange:
    batches: BalancedBatches
    start: int
    stop: int
    schedule: Schedule

    def __iter__(self):
        for step in range(self.start, self.stop):
            for k in range(self.schedule.accumulate):
                yield self.batches.draw(self.schedule.micro_index(step, k))

    def __len__(self) -> int:
        return max(0, self.stop - self.start) * self.schedule.accumulate


class MixtureDataset(torch.utils.data.Dataset):
    """Indexed by (shard, frame) keys: one training sample per key, as a dict of tensors.

    Sample fields (H history frames, K chunk steps):
      front [H,3,S,S] float, front_valid [H]            history images, False outside the episode
      first_frame [H]                                   the slot that gets c_first (see `_first_frame`)
      wrist [2,3,S,S], wrist_present [2]                left/right wrist at t (zeros + False if absent)
      camera_target [H,9], camera_valid [H]             9-D pose targets (human: anchor frame), qw ≥ 0
      state [23], state_mask [23]                       normalized, masked entries 0
      action [K,23], action_mask [K,23]                 normalized; mask False on padding too
      text [L] int                                      hashed words of `task` (0 = padding)
      subtask int                                       vocabulary index, −1 where none
      subtask_text [L] int                              hashed words of the frame's subtask, or of `task`
                                                        where it has none (conditions the action expert)
      human bool, reanchored bool, anchor_pose [7]      group, and the anchor's world pose (for inference)
    """

    def __init__(
        self,
        mixture: Mixture,
        shards: list[ShardEntry],
        normalization: dict[str, dict],
        settings: SampleSettings,
        subtask_vocab: tuple[str, ...] = (),
        loader: str = "fast",
    ):
        if loader not in LOADERS:
            raise TrainerError(f"--loader must be one of {LOADERS}, got {loader!r}")
        self.mixture, self.shards, self.settings, self.loader = mixture, shards, settings, loader
        self.window = mixture.window
        self.normalization = normalization
        self.reanchor = {s["name"]: s["group"] in mixture.reanchor_groups for s in shards}
        index = {text: i for i, text in enumerate(subtask_vocab)}
        self._subtask_maps = []
        self._subtask_texts: list[dict[int, str]] = []  # every shard's, robot ones too: they condition
        for s in shards:  # shard-local subtask index → vocabulary index (−1: none or not in the vocabulary)
            local = _shard_subtasks(mixture.shard_root(s))
            table = np.full(max(local, default=-1) + 2, -1, dtype=np.int64)  # last entry serves index −1
            for i, text in local.items():
                table[i] = index.get(text, -1)
            self._subtask_maps.append(table)
            self._subtask_texts.append(local)
        self._datasets: dict[int, object] = {}  # opened lazily, so every loader worker opens its own
        self._readers: dict[int, ShardReader] = {}

    def __len__(self) -> int:
        return sum(int(s["frames"]) for s in self.shards)

    def delta_timestamps(self, shard: int) -> dict[str, list[float]]:
        fps = float(self.shards[shard]["fps"])
        history = [k / fps for k in self.window.history_offsets]
        chunk = [k / fps for k in range(self.window.chunk_length)]
        return {
            self.mixture.history_key: history,
            _F["camera_pose"]: history,
            _F["camera_pose_valid"]: history,
            _F["action"]: chunk,
            _F["action_mask"]: chunk,
        }

    def dataset(self, shard: int):
        """LeRobot's own reader of a shard (`loader="lerobot"`, and the reference the tests compare with)."""
        if shard not in self._datasets:
            from lerobot.datasets import LeRobotDataset

            s = self.shards[shard]
            self._datasets[shard] = LeRobotDataset(
                f"activescale/{s['name']}",
                root=self.mixture.shard_root(s),
                delta_timestamps=self.delta_timestamps(shard),
                video_backend="pyav",
            )
        return self._datasets[shard]

    def reader(self, shard: int) -> ShardReader:
        """The fast reader of a shard (`trainer.loader`): the same items; per shard only per-episode arrays
        are held (one reader per shard per worker, so they must not grow with frames)."""
        if shard not in self._readers:
            s = self.shards[shard]
            cameras = [self.mixture.history_key, *(image_key(r) for r in WRIST_ROLES)]
            self._readers[shard] = ShardReader(
                self.mixture.shard_root(s),
                self.delta_timestamps(shard),
                columns=[*_ITEM_COLUMNS],
                video_keys=[c for c in dict.fromkeys(cameras) if c in s.get("cameras", [])],
            )
        return self._readers[shard]

    def episode_start(self, shard: int, episode_index: int) -> tuple[int, int]:
        """(first global frame, length) of an episode of a shard."""
        if self.loader == "fast":
            return self.reader(shard).episode_bounds(episode_index)
        episodes = self.dataset(shard).meta.episodes
        return int(episodes["dataset_from_index"][episode_index]), int(episodes["length"][episode_index])

    def item(self, shard: int, frame: int) -> dict:
        """The shard's item at a global frame, as numpy arrays (video frames uint8 `[.., H, W, 3]`), from
        the fast reader or from LeRobot's (converted: its float frames are exactly uint8 / 255)."""
        if self.loader == "fast":
            return self.reader(shard).item(frame)
        raw = self.dataset(shard)[frame]
        out = {}
        for key, value in raw.items():
            if image_role(key) is not None:
                out[key] = np.moveaxis(np.round(value.numpy() * 255.0).astype(np.uint8), -3, -1)
            else:
                out[key] = value.numpy() if isinstance(value, torch.Tensor) else value
        return out

    def current_subtask(self, shard: int, frame: int) -> str | None:
        """The recorded subtask text of a shard's frame, or None where it has none."""
        if self.loader == "fast":
            index = int(self.reader(shard).value("subtask_index", frame))  # no frame decoded
        else:
            index = int(self.item(shard, frame)["subtask_index"])
        return self._subtask_texts[shard].get(index) if index >= 0 else None

    def task(self, shard: int, frame: int) -> str:
        """The episode task text of a shard's frame."""
        if self.loader == "fast":
            reader = self.reader(shard)
            return reader.tasks[int(reader.value("task_index", frame))]  # no frame decoded
        return self.item(shard, frame).get("task", "")

    def conditioning(self, shard: int, frame: int) -> tuple[str, str]:
        """The words the sample's `subtask_text` holds, i.e. what conditions the action expert in
        training, and where they come from: ("recorded subtask" | "episode task", text)."""
        recorded = self.current_subtask(shard, frame)
        return ("recorded subtask", recorded) if recorded is not None else ("episode task", self.task(shard, frame))

    def _windows(self, item: dict) -> Windows:
        """The item as one window (history camera poses, state, action chunk), padding masked out."""
        return Windows(
            camera_history=np.asarray(item[_F["camera_pose"]], np.float64)[None],
            camera_history_valid=(
                np.asarray(item[_F["camera_pose_valid"]]).reshape(-1) & ~np.asarray(item[f"{_F['camera_pose']}_is_pad"])
            )[None],
            state=np.asarray(item[_F["state"]], np.float64)[None],
            state_mask=np.asarray(item[_F["state_mask"]], bool)[None],
            action=np.asarray(item[_F["action"]], np.float64)[None],
            action_mask=(
                np.asarray(item[_F["action_mask"]], bool) & ~np.asarray(item[f"{_F['action']}_is_pad"])[:, None]
            )[None],
            anchor_found=np.zeros(1, dtype=bool),
        )

    def _wrists(self, item: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Left/right wrist images at t, and which are present (zeros where absent)."""
        size = self.settings.image_size
        wrist = torch.zeros(len(WRIST_ROLES), 3, size, size)
        present = torch.zeros(len(WRIST_ROLES), dtype=torch.bool)
        for k, role in enumerate(WRIST_ROLES):
            image = item.get(image_key(role))
            if image is not None:
                wrist[k] = resize_frames(image[None], size)[0]
                present[k] = True
        return wrist, present

    def __getitem__(self, key: tuple[int, int]) -> dict[str, torch.Tensor]:
        shard_index, frame = key
        shard = self.shards[shard_index]
        item = self.item(shard_index, int(frame))
        s = self.settings

        history_pad = np.asarray(item[f"{self.mixture.history_key}_is_pad"])
        windows = self._windows(item)
        reanchor = self.reanchor[shard["name"]]
        world_history = windows.camera_history[0]
        windows = reanchor_windows(windows) if reanchor else continuous_windows(windows)
        anchor_slot, found = earliest_usable(windows.camera_history_valid[0])
        anchor_pose = world_history[anchor_slot, :7] if (reanchor and found) else np.array([0, 0, 0, 0, 0, 0, 1.0])

        stats = self.normalization[shard["source"]]
        state = normalize(windows.state[0], windows.state_mask[0], stats["state"], s.norm)
        action = normalize(windows.action[0], windows.action_mask[0], stats["action"], s.norm)
        camera_valid = windows.camera_history_valid[0]
        camera = np.where(camera_valid[:, None], windows.camera_history[0], 0.0)
        camera[:, 3:7] *= np.where(camera[:, 6:7] < 0, -1.0, 1.0)  # q and −q are one rotation: one L1 target
        wrist, present = self._wrists(item)

        subtask = int(item["subtask_index"])
        task = item.get("task", "")
        current = self._subtask_texts[shard_index].get(subtask, task) if subtask >= 0 else task
        return {
            "front": resize_frames(item[self.mixture.history_key], s.image_size),
            "front_valid": torch.from_numpy(~history_pad),
            "first_frame": torch.from_numpy(_first_frame(~history_pad, camera_valid)),
            "wrist": wrist,
            "wrist_present": present,
            "camera_target": torch.from_numpy(camera.astype(np.float32)),
            "camera_valid": torch.from_numpy(camera_valid.copy()),
            "state": torch.from_numpy(state.astype(np.float32)),
            "state_mask": torch.from_numpy(windows.state_mask[0].copy()),
            "action": torch.from_numpy(action.astype(np.float32)),
            "action_mask": torch.from_numpy(windows.action_mask[0].copy()),
            "text": torch.from_numpy(hash_words(task, s.text_length, s.text_buckets)),
            "subtask": torch.tensor(self._subtask_maps[shard_index][subtask], dtype=torch.int64),
            "subtask_text": torch.from_numpy(hash_words(current, s.text_length, s.text_buckets)),
            "human": torch.tensor(shard["group"] == "human"),
            "reanchored": torch.tensor(bool(reanchor and found)),
            "anchor_pose": torch.from_numpy(anchor_pose.astype(np.float32)),
        }


def _first_frame(inside: np.ndarray, camera_valid: np.ndarray) -> np.ndarray:
    """One-hot slot of c_first: the earliest history frame inside the episode with a valid camera pose
    (the window's anchor), or the earliest inside the episode when no frame has a valid pose."""
    slot, found = earliest_usable(inside & camera_valid)
    if not found:
        slot, _ = earliest_usable(inside)
    out = np.zeros(len(inside), dtype=bool)
    out[slot] = True
    return out


def resize_frames(frames: np.ndarray, size: int) -> torch.Tensor:
    """`[N, H, W, 3]` uint8 → `[N, 3, size, size]` float in [0, 1]: squashed, not cropped (every view
    keeps its whole field), by area averaging in uint8 (OpenCV), before any float copy is made."""
    frames = np.asarray(frames)
    out = np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])
    return torch.from_numpy(out).permute(0, 3, 1, 2).float().div_(255.0)


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
