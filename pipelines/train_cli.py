"""``justlmd train --config lmd_synth_tiny [key=value ...]``, and the launch entry for
many processes: ``torchrun ... -m justlmd.pipelines.train_cli`` / ``accelerate launch -m
justlmd.pipelines.train_cli`` (what ``-m justlmd.pipelines.training`` was).

``mode: train`` runs :class:`justlmd.pipelines.training.Trainer`, ``mode: distill`` the
:class:`justlmd.pipelines.distillation.DistillTrainer` (a Trainer subclass); this module knows
both, so neither of them imports the other back.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .distillation import DistillTrainer
from .training import DEFAULT_CONFIG, Trainer, bundled_configs, load_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        default=DEFAULT_CONFIG,
        help="a YAML training config, or the name of a packaged one: "
        + ", ".join(bundled_configs())
        + " (default: %(default)s)",
    )
    p.add_argument("overrides", nargs="*", help="config overrides, e.g. max_steps=200 data.data_dir=DIR")
    p.add_argument("--no-export", action="store_true", help="do not write the pipeline folder at the end")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    if cfg.mode not in ("train", "distill"):
        raise ValueError(f"mode must be 'train' or 'distill', got {cfg.mode!r}")
    if cfg.mode == "distill":
        trainer: Trainer = DistillTrainer(cfg, show_progress=not args.no_progress)
    else:
        trainer = Trainer(cfg, show_progress=not args.no_progress)
    trainer.setup()
    summary = trainer.train()
    summary["command"] = " ".join(["justlmd train --config", str(args.config), *args.overrides])
    if trainer.accelerator.is_main_process:
        summary["final_validation"] = trainer.validate()
        summary.update(trainer.sample_metrics())
        if not args.no_export:
            path = trainer.export(summary=summary)
            summary["pipeline"] = str(path)
        (Path(cfg.output_dir) / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
        print(json.dumps({k: v for k, v in summary.items() if k != "last"}, indent=2, default=str))
    trainer.accelerator.wait_for_everyone()
    trainer.accelerator.end_training()
    return 0


if __name__ == "__main__":  # torchrun / accelerate launch entry
    parser = argparse.ArgumentParser(prog="python -m justlmd.pipelines.train_cli")
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
