"""Average the denoiser weights of two pipelines fine-tuned from one another (WiSE-FT).

A fine-tune that teaches a model one thing (say, acting out the keyword lines) can cost it
another (moving like the dancers). Averaging the weights of the model before and after the
fine-tune (Wortsman et al., "Robust fine-tuning of zero-shot models", CVPR 2022) often keeps part of
both; it costs nothing to train. Both pipelines must share the architecture and the normalisers
(a fine-tune of one from the other with ``model.init_from`` on the same data does).

    python -m justlmd.pipelines.weight_average BEFORE AFTER --out DIR [--weight 0.5]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["average_pipelines", "main"]

# Config entries that may differ between the two (where they were loaded from).
_IGNORED_CONFIG = {"_name_or_path", "_diffusers_version", "_class_name"}


def _normaliser_state(norm) -> dict:
    return {k: v.detach().cpu() for k, v in norm.state_dict().items()}


def _same_state(a: dict, b: dict) -> bool:
    import torch

    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def average_pipelines(first: str | Path, second: str | Path, out: str | Path, weight: float = 0.5) -> dict:
    """Write to ``out`` the pipeline of ``first`` whose denoiser weights are
    ``(1 - weight) * first + weight * second``; returns what was done (for a model card).

    Raises:
        ValueError: ``weight`` outside [0, 1]; the two denoisers differ in architecture, music
            recipe or normalisers; either is a distilled student; ``out`` exists.
    """
    import torch

    from .pipeline_lmd import LMDPipeline

    w = float(weight)
    if not 0.0 <= w <= 1.0:
        raise ValueError(f"--weight must be in [0, 1], got {weight!r}")
    out = Path(out)
    if out.exists():
        raise ValueError(f"{out} exists; choose a new folder")
    pipes = []
    for name in (first, second):
        if not (Path(name) / "model_index.json").is_file():
            raise ValueError(f"{name}: not a pipeline folder (no model_index.json)")
        pipes.append(LMDPipeline.from_pretrained(str(name)))
    a, b = pipes
    for p, name in ((a, first), (b, second)):
        if p.distillation:
            raise ValueError(f"{name} is a distilled student; average diffusion models (teachers)")
    ca = {k: v for k, v in a.denoiser.config.items() if k not in _IGNORED_CONFIG}
    cb = {k: v for k, v in b.denoiser.config.items() if k not in _IGNORED_CONFIG}
    if ca != cb:
        diff = sorted(k for k in ca.keys() | cb.keys() if ca.get(k) != cb.get(k))
        raise ValueError(f"{first} and {second}: the denoisers differ in {', '.join(diff)}")
    for attr in ("normalizer", "music_normalizer"):
        if not _same_state(_normaliser_state(getattr(a, attr)), _normaliser_state(getattr(b, attr))):
            raise ValueError(
                f"{first} and {second}: the {attr}s differ, so the same weights would mean different "
                "motion; average only a fine-tune and its start, trained on the same data"
            )
    sa, sb = a.denoiser.state_dict(), b.denoiser.state_dict()
    mixed = {}
    for k, va in sa.items():
        vb = sb[k]
        if va.is_floating_point():
            mixed[k] = ((1.0 - w) * va.double() + w * vb.double()).to(va.dtype)
        elif not torch.equal(va, vb):
            raise ValueError(f"{first} and {second}: the non-float weight {k!r} differs")
        else:
            mixed[k] = va
    a.denoiser.load_state_dict(mixed)
    # Written next to the target and renamed: a failed save leaves no half-written folder.
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    info = {"first": str(first), "second": str(second), "weight_of_second": w}
    try:
        a.save_pretrained(str(tmp))
        (tmp / "weight_average.json").write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m justlmd.pipelines.weight_average",
        description="average the denoiser weights of a pipeline and its fine-tune (WiSE-FT) into a new pipeline folder",
    )
    ap.add_argument("first", help="pipeline folder: the model before the fine-tune")
    ap.add_argument("second", help="pipeline folder: the fine-tuned model")
    ap.add_argument("--out", required=True, help="new pipeline folder to write")
    ap.add_argument("--weight", type=float, default=0.5, help="share of the second model (0..1, default 0.5)")
    args = ap.parse_args(argv)
    try:
        info = average_pipelines(args.first, args.second, args.out, args.weight)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({**info, "out": args.out}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
