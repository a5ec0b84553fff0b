"""The models bundled with the package, and where both front ends (``justlmd generate``, the
demo) find them. Light: no torch or diffusers at import."""

from __future__ import annotations

from pathlib import Path

PRETRAINED = Path(__file__).resolve().parent / "pretrained"
#: The default teacher (trained on LMD-Synth 2; see its README.md).
DEFAULT_MODEL = PRETRAINED / "lmd-synth-tiny"
#: The bundled few-step student of DEFAULT_MODEL (``justlmd train`` mode distill; see its README).
FAST_MODEL = PRETRAINED / "lmd-synth-tiny-fast"
#: The teacher trained on real AIST++ dancers (LMD-Synth 3; not the default, see its README).
REAL_DANCER_MODEL = PRETRAINED / "lmd-synth3-tiny"
#: Its bundled few-step student.
REAL_DANCER_FAST_MODEL = PRETRAINED / "lmd-synth3-tiny-fast"
_STUDENTS = {DEFAULT_MODEL: FAST_MODEL, REAL_DANCER_MODEL: REAL_DANCER_FAST_MODEL}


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


def student_of(model) -> Path | None:
    """The bundled distilled student of a bundled teacher folder; None for any other folder or
    when that student is not installed."""
    if model is None:
        return None
    path = Path(model).resolve()
    for teacher, student in _STUDENTS.items():
        if path == teacher.resolve() and (student / "model_index.json").is_file():
            return student
    return None
