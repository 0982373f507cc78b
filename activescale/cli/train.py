"""`activescale train`: the bundled policy on an exported mixture. Its option flags are generated
from `trainer.config.TrainOptions` and `ModelConfig` (`activescale.cli.options`)."""

import argparse
import os
from typing import Any

from activescale.cli.common import UsageError

HELP = "train the bundled camera-token policy on an exported mixture"
DESCRIPTION = """\
Train the small camera-token policy (trainer/) on a mixture.json: shards read with LeRobot and the manifest's
window (front history t-48, t-32, t-16, t; 50-step action chunk), human windows re-anchored, state/action
normalized per source, masked dimensions and padding left out of every loss. --preset mid co-trains human and
robot shards 1:1 with L = L_subtask^H + 0.2 L_flow^H + L_flow^R + 0.2 L_cam; --preset post trains on the AMP
shards only with L = L_flow + 0.2 L_cam (--init CKPT starts from a mid run). The FAST token objective is not
implemented. Writes OUT/checkpoints/step-N.pt every --save-every steps and at the end, OUT/metrics.jsonl (one
line per step), OUT/loss_curve.png; --resume continues a run exactly."""
RESUME_HELP = (
    "continue from CKPT, or (no value) from the newest checkpoint in --out, with its own settings: a flag "
    "that differs from them is refused (but --steps/--device/--workers/--threads/--loader/--save-every); "
    "a larger --steps goes on past the schedule's end at its final rate"
)


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from activescale.cli.options import add_flags
    from trainer.config import ModelConfig, TrainOptions

    train = subparsers.add_parser("train", parents=[common], help=HELP, description=DESCRIPTION)
    add_flags(train, TrainOptions)
    train.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="run folder: checkpoints/, metrics.jsonl, loss_curve.png, config.json",
    )
    train.add_argument("--resume", nargs="?", const="latest", metavar="CKPT", help=RESUME_HELP)
    add_flags(train, ModelConfig)
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from activescale.cli.options import values
    from trainer.config import ModelConfig, TrainOptions
    from trainer.train import train

    chosen, architecture = values(args, TrainOptions), values(args, ModelConfig)
    try:
        model = ModelConfig(**architecture)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    options = TrainOptions(model=model, **chosen)
    # the flags given: --resume and --init refuse one that differs from the checkpoint's
    given = {*chosen, *architecture}
    result = train(options, args.out, resume=args.resume, progress=not args.no_progress, given=given)
    if result.checkpoint is None and int(os.environ.get("RANK", 0)):
        return 0  # a torchrun rank other than 0: rank 0 reports
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
    print(f"trained --preset {options.preset} to step {result.step}: {losses}")
    print(f"  checkpoint {result.checkpoint}\n  metrics    {result.metrics}\n  loss curve {result.loss_curve}")
    return 0
