"""Every option of the trainer and its default, in one place, importable without torch.

`activescale train` and `activescale infer` are generated from these dataclasses: a field with a
`Flag` in its metadata (`option(...)`) becomes a flag of that name, type, default and help (the
command line builds its parser without importing torch), so an option is added here and nowhere
else. `trainer.train` runs a `TrainOptions`, `trainer.infer` an `InferOptions`, `trainer.model`
builds a `ModelConfig`, and `SampleSettings` (stored in checkpoints, so inference builds samples as
training did) takes its image and text sizes from the model's.
"""

from dataclasses import MISSING, asdict, dataclass, field
from typing import Any

import schemas
from core.errors import ActivescaleError
from transforms.normalize import MODES

FLOW_STEPS = 10  # Euler steps of the flow at inference (`generate`, `infer --flow-steps`)
INFER_REPEATS = 20  # timed chunks of `infer` after its warm-up ones
LOADERS = ("fast", "lerobot")  # trainer.loader, or LeRobot's own LeRobotDataset (the reference)
PRECISIONS = ("auto", "fp32", "bf16")  # auto: bf16 autocast on CUDA, fp32 on CPU
PRESET_NAMES = ("mid", "post")  # trainer.objective.PRESETS (which needs torch)
DEVICES = ("cpu", "cuda")


class TrainerError(ActivescaleError, RuntimeError):
    """A mixture, preset, checkpoint or option the trainer cannot work with; the message says why."""


@dataclass(frozen=True)
class Flag:
    """How a field appears on the command line. `help` may name `{default}` (the field's default) and
    `{defaults.NAME}` (another field's or property's, for classes whose fields all have defaults).
    The flag is `--name-with-dashes`; a bool field takes on/off."""

    help: str
    metavar: str | None = None
    choices: tuple[str, ...] | None = None
    minimum: int | None = None  # whole numbers below it are refused by the parser (exit 2)
    required: bool = False


def option(default: Any = MISSING, *, default_factory: Any = MISSING, **flag: Any) -> Any:
    """A dataclass field that is also a command-line flag (`Flag`'s fields as keywords)."""
    return field(default=default, default_factory=default_factory, metadata={"flag": Flag(**flag)})


def flag_of(f: Any) -> Flag | None:
    """The `Flag` of a dataclass field, or None for a field the command line does not set."""
    return f.metadata.get("flag")


@dataclass(frozen=True)
class ModelConfig:
    dim: int = option(64, help="token width (default {default})")
    depth: int = option(2, help="prefix transformer layers (default {default})")
    expert_depth: int = option(2, help="action-expert layers (default {default})")
    heads: int = option(4, help="attention heads (default {default})")
    mlp_ratio: float = 4.0
    image_size: int = option(32, help="every view is resized to this square size (default {default})")
    patch_size: int = option(
        8,
        help="image patch size (default {default}: {defaults.patches} tokens per view at "
        "{defaults.image_size}x{defaults.image_size})",
    )
    history: int = 4  # taken from the mixture's window when a run starts
    wrist_views: int = 2
    chunk_length: int = 50  # taken from the mixture's window when a run starts
    action_dim: int = schemas.STATE_DIM
    camera_dim: int = schemas.CAMERA_POSE_DIM
    text_length: int = 16  # words of the task, and of the subtask, each
    text_buckets: int = 1024
    subtask_vocab: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} is not divisible by heads {self.heads}")
        if self.image_size % self.patch_size or self.patch_size % 2:
            raise ValueError(
                f"image size {self.image_size} must be a multiple of an even patch size, got patch {self.patch_size}"
            )

    @property
    def patches(self) -> int:
        return (self.image_size // self.patch_size) ** 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        return cls(**{**d, "subtask_vocab": tuple(d.get("subtask_vocab", ()))})


@dataclass(frozen=True)
class SampleSettings:
    """What turns a LeRobot item into a model sample (stored in checkpoints, so inference matches training)."""

    image_size: int = ModelConfig.image_size
    text_length: int = ModelConfig.text_length
    text_buckets: int = ModelConfig.text_buckets
    norm: str = "quantile"

    def __post_init__(self) -> None:
        if self.norm not in MODES:
            raise TrainerError(f"--norm must be one of {MODES}, got {self.norm!r}")

    @classmethod
    def of(cls, model: ModelConfig, norm: str) -> "SampleSettings":
        return cls(model.image_size, model.text_length, model.text_buckets, norm)


@dataclass
class TrainOptions:
    mixture: str = option(
        required=True, metavar="FILE", help="mixture.json (or its folder) written by `activescale export lerobot`"
    )
    preset: str = option(
        "mid",
        required=True,
        choices=PRESET_NAMES,
        help="mid: human+robot co-training 1:1; post: AMP shards only",
    )
    steps: int = option(
        1000,
        required=True,
        minimum=1,
        metavar="N",
        help="optimisation steps in total (a resumed run stops at N too)",
    )
    batch_size: int = option(
        8,
        minimum=1,
        metavar="B",
        help="samples per micro-batch on each rank, split human:robot by the group weights (default {default})",
    )
    accumulate: int = option(
        1,
        minimum=1,
        metavar="N",
        help="micro-batches whose gradients are averaged into one optimizer step (default {default}); "
        "the step's batch is B x N x ranks",
    )
    lr: float = option(3e-4, help="peak AdamW learning rate (default {default:g}; warm-up, then cosine to 10%)")
    weight_decay: float = 0.01
    warmup: int | None = None  # default: 5 % of the steps, at most 500
    grad_clip: float = 1.0
    seed: int = option(0, help="seed of the initialisation, batches and flow noise (default {default})")
    norm: str = option(
        "quantile",
        choices=MODES,
        help="state/action normalization from the manifest's per-source stats (default quantile: q01/q99 to -1/+1)",
    )
    save_every: int = option(
        500, minimum=1, metavar="N", help="checkpoint every N steps (default {default}) and at the end"
    )
    workers: int = option(
        2, metavar="N", help="data-loading processes per rank (default {default}; 0 loads in the main process)"
    )
    device: str = option("cpu", choices=DEVICES, help="where the model runs (default {default})")
    precision: str = option(
        "auto",
        choices=PRECISIONS,
        help="auto (default): bf16 autocast on CUDA, fp32 on CPU; fp32; bf16 (autocast on either device)",
    )
    threads: int | None = option(
        None, metavar="N", help="torch CPU threads (default torch's; 1 is fastest for the tiny default model)"
    )
    init: str | None = option(
        None,
        metavar="CKPT",
        help="start from this checkpoint's weights and architecture (e.g. post-training from a mid run)",
    )
    loader: str = option(
        "fast",
        choices=LOADERS,
        help="how shards are read: fast (default; each requested frame decoded once, frame tables as arrays) or "
        "lerobot (LeRobot's own LeRobotDataset, the reference; several times the CPU per sample)",
    )
    priority_weighting: bool = option(
        True,
        help="on (default): where the mixture carries curate's clip_priority, draw a shard's clips in proportion to "
        "priority x frames (the shard's share and the human:robot split unchanged); off: frames uniformly",
    )
    # The learning-rate schedule's horizon (None: `steps`). A resumed run keeps its checkpoint's, so a
    # larger --steps goes on at the schedule's final rate instead of stretching the cosine.
    schedule_steps: int | None = None
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "accumulate", "save_every", "schedule_steps"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise TrainerError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.workers < 0:
            raise TrainerError(f"--workers must be 0 or more, got {self.workers}")
        if self.precision not in PRECISIONS:
            raise TrainerError(f"--precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.loader not in LOADERS:
            raise TrainerError(f"--loader must be one of {LOADERS}, got {self.loader!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @property
    def horizon(self) -> int:
        """The step the cosine schedule reaches its final rate at."""
        return self.schedule_steps or self.steps

    @classmethod
    def from_dict(cls, d: dict) -> "TrainOptions":
        """Options saved in a checkpoint (checked by `trainer.checkpoint`, which fills options added since)."""
        return cls(**{**d, "model": ModelConfig.from_dict(d["model"])})


@dataclass(frozen=True)
class InferOptions:
    checkpoint: str = option(
        required=True, metavar="CKPT", help="a checkpoint file, or a run folder (its newest checkpoint)"
    )
    mixture: str = option(required=True, metavar="FILE", help="mixture.json (or its folder) holding the episode")
    episode: str = option(
        required=True, metavar="EPISODE_ID", help="episode id as in the manifest's episode_ids, e.g. amp/<name>"
    )
    frame: int | None = option(
        None, metavar="T", help="frame of the episode (default: the first with a full history, 48)"
    )
    device: str = option("cpu", choices=DEVICES, help="where to run and time the model (default {default})")
    flow_steps: int = option(FLOW_STEPS, minimum=1, metavar="N", help="Euler integration steps (default {default})")
    repeats: int = option(
        INFER_REPEATS, minimum=1, metavar="N", help="timed generations after 2 warm-up ones (default {default})"
    )
    seed: int = option(0, help="seed of the initial noise (default {default})")
    subtask: str | None = option(
        None,
        metavar="TEXT",
        help="condition the chunk on this subtask instead of the one the model predicts (printed either way)",
    )
    threads: int | None = option(None, metavar="N", help="torch CPU threads (default torch's)")

    def __post_init__(self) -> None:
        if self.flow_steps < 1 or self.repeats < 1:
            raise TrainerError("--flow-steps and --repeats must be at least 1")
