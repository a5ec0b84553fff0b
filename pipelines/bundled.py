"""The models bundled with the package, and where both front ends (``justlmd generate``, the
demo) find them. Light: no torch or diffusers at import."""

from __future__ import annotations

from pathlib import Path

PRETRAINED = Path(__file__).resolve().parent / "pretrained"
#: The default teacher (trained on LMD-Synth 2; see its README.md).
DEFAULT_MODEL = PRETRAINED / "lmd-synth-tiny"
#: The bundled few-step student of DEFAULT_MODEL (``justlmd train`` mode distill; see its README).
FAST_MODEL = PRETRAINED / "lmd-synth-tiny-fast"


def default_model_path() -> Path:
    """The bundled pipeline folder (trained on LMD-Synth; see its README.md)."""
    if not (DEFAULT_MODEL / "model_index.json").is_file():
        raise FileNotFoundError(
            f"the bundled model is missing at {DEFAULT_MODEL}; pass --model DIR (a folder written by "
            "LMDPipeline.save_pretrained or justlmd train)"
        )
    return DEFAULT_MODEL


def fast_model_path() -> Path | None:
    """The bundled distilled student of the default model, or None when it is not installed."""
    return FAST_MODEL if (FAST_MODEL / "model_index.json").is_file() else None
