"""``3d43d train``: train 3D43D, an ablation or an OccNet baseline into a run folder.

    3d43d train --preset cpu --model 3d43d --data ROOT --categories car,chair,airplane --out runs/NAME
    3d43d train --out runs/NAME --resume            # continue exactly where it stopped
    3d43d train ... --config FILE.toml --train.lr 3e-4   # any config field as a flag

Precedence: base (paper) < --preset < --model < --config < flags. On --resume the run's saved
config is the starting point instead; only fields that do not change what a step computes
(max_steps and epochs, unless train.lr_schedule is cosine; the *_every intervals, device, data.root) may differ.

torch is imported only when training starts (``recon.runs``, ``recon.train`` inside the
functions), so ``3d43d --help`` and ``3d43d train --help`` stay fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core.configs import add_arguments as add_config_arguments
from core.configs import apply_overrides, load_toml, merge_overrides, overrides_from_args
from core.errors import InputError
from recon.config import MODEL_NAMES, PRESETS, ExperimentConfig, resolve_config

HELP = "train 3D43D, its ablations (p, p+c) or OccNet baselines on a posed multi-view data set"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=list(PRESETS), default=None,
                        help="settings preset: smoke (seconds), cpu (the CPU study), paper (default)")
    parser.add_argument("--model", choices=list(MODEL_NAMES), default=None, help="which model (default 3d43d)")
    parser.add_argument("--data", default=None, help="data-set folder (sets data.root)")
    parser.add_argument("--categories", default=None, help="comma-separated categories (sets data.categories)")
    parser.add_argument("--encoder-weights", default=None, metavar="PATH",
                        help="local ResNet weights (.safetensors or a torch state dict) for the image "
                             "encoder (sets model.encoder_weights; default: random initialization)")
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--config", default=None, help="TOML file of config overrides")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    group = parser.add_argument_group("config fields (dotted, as in config.toml)")
    add_config_arguments(group, ExperimentConfig, skip=("data.root", "data.categories", "model.name", "model.encoder_weights"))  # type: ignore[arg-type]


def _shortcuts(args: argparse.Namespace) -> dict[str, object]:
    out: dict[str, object] = {}
    if args.data is not None:
        out["data.root"] = args.data
    if args.categories is not None:
        out["data.categories"] = args.categories
    if args.encoder_weights is not None:
        out["model.encoder_weights"] = args.encoder_weights
    return out


def resolve(args: argparse.Namespace) -> ExperimentConfig:
    """The config this invocation asks for (see the module docstring for precedence)."""
    from recon import runs

    overrides = {**overrides_from_args(args), **_shortcuts(args)}
    if args.resume:
        out = Path(args.out)
        if not runs.config_path(out).is_file():
            raise InputError("nothing to resume: no config.toml", out)
        cfg = runs.read_config(out)
        if args.preset is not None or args.model is not None:
            wanted = resolve_config(args.preset or "paper", args.model)
            if args.model is not None and wanted.model.name != cfg.model.name:
                raise InputError(f"the run trains {cfg.model.name!r}, not {args.model!r}", out)
        layers = [load_toml(args.config)] if args.config is not None else []
        return apply_overrides(cfg, merge_overrides(ExperimentConfig, *layers, overrides))
    return resolve_config(args.preset or "paper", args.model, args.config, overrides)


def run(args: argparse.Namespace) -> int:
    from recon.train import Trainer

    cfg = resolve(args)
    from core.outputs import check_outputs
    check_outputs(folders={"--out": args.out}, inputs={"--data": cfg.data.root})
    trainer = Trainer(cfg, args.out, resume=args.resume, progress=not args.no_progress)
    print(f"training {cfg.model.name} on {len(trainer.train_set)} objects "
          f"({', '.join(trainer.categories)}), {trainer.total_steps} steps on {trainer.device}; run folder {args.out}")
    summary = trainer.run()
    best = f"{summary['best_iou']:.3f} at step {summary['best_step']}" if summary["val_objects"] else "n/a (no validation)"
    print(f"done: {summary['steps']} steps ({summary['steps_this_session']} now) in {summary['seconds']:.0f} s; "
          f"best validation IoU {best}; checkpoints in {Path(args.out) / 'checkpoints'}")
    return 0
