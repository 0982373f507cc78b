"""Every option of the trainer and its default, in one place, importable without torch.

`activescale train`'s flags take their defaults from these dataclasses (the command line builds its
parser without importing torch), `trainer.train` runs a `TrainOptions`, `trainer.model` builds a
`ModelConfig`, and `SampleSettings` (stored in checkpoints, so inference builds samples as training
did) takes its image and text sizes from the model's.
"""

from dataclasses import asdict, dataclass, field

import schemas
from core.errors import ActivescaleError
from transforms.normalize import MODES

FLOW_STEPS = 10  # Euler steps of the flow at inference (`generate`, `infer --flow-steps`)
INFER_REPEATS = 20  # timed chunks of `infer` after its warm-up ones
LOADERS = ("fast", "lerobot")  # trainer.loader, or LeRobot's own LeRobotDataset (the reference)
PRECISIONS = ("auto", "fp32", "bf16")  # auto: bf16 autocast on CUDA, fp32 on CPU


class TrainerError(ActivescaleError, RuntimeError):
    """A mixture, preset, checkpoint or option the trainer cannot work with; the message says why."""


@dataclass(frozen=True)
class ModelConfig:
    dim: int = 64  # token width
    depth: int = 2  # prefix transformer layers
    expert_depth: int = 2  # action-expert layers
    heads: int = 4
    mlp_ratio: float = 4.0
    image_size: int = 32  # every view is resized to this square size
    patch_size: int = 8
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
    mixture: str
    preset: str = "mid"
    steps: int = 1000
    batch_size: int = 8  # samples per micro-batch on each rank
    accumulate: int = 1  # micro-batches per optimizer step (gradient accumulation)
    lr: float = 3e-4
    weight_decay: float = 0.01
    warmup: int | None = None  # default: 5 % of the steps, at most 500
    grad_clip: float = 1.0
    seed: int = 0
    norm: str = "quantile"
    save_every: int = 500
    workers: int = 2  # DataLoader processes per rank
    device: str = "cpu"
    precision: str = "auto"  # see PRECISIONS
    threads: int | None = None  # torch CPU threads (None: torch's default); 1 is fastest for tiny models
    init: str | None = None
    loader: str = "fast"  # trainer.loader's reader, or "lerobot" (LeRobotDataset, the reference)
    # Within a shard, draw clips in proportion to their curation priority × frames (where the mixture
    # carries `clip_priority`); off: frames uniformly.
    priority_weighting: bool = True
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
