"""The bundled model cards carry the Hub metadata a user expects (datasets, base_model)."""

from __future__ import annotations

from pathlib import Path

import yaml

PRETRAINED = Path(__file__).resolve().parents[1] / "pipelines" / "pretrained"


def _front_matter(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("---\n"), f"{path}: no YAML front matter"
    return yaml.safe_load(text.split("---\n", 2)[1])


def test_bundled_cards_name_their_data_and_the_student_its_teacher():
    teacher = _front_matter(PRETRAINED / "lmd-synth-tiny" / "README.md")
    student = _front_matter(PRETRAINED / "lmd-synth-tiny-fast" / "README.md")
    for meta in (teacher, student):
        assert meta["library_name"] == "diffusers" and meta["datasets"] == ["lmd-synth-2"]
    assert student["base_model"] == "lmd-synth-tiny" and student["base_model_relation"] == "finetune"
    assert (PRETRAINED / student["base_model"] / "model_index.json").is_file()


def test_the_real_dancer_model_credits_aistpp_and_loads():
    from justlmd.pipelines import LMDPipeline

    card = PRETRAINED / "lmd-synth3-tiny" / "README.md"
    meta = _front_matter(card)
    assert meta["datasets"] == ["lmd-synth-3", "aist++"] and meta["base_model"] == "lmd-synth-tiny"
    assert (PRETRAINED / meta["base_model"] / "model_index.json").is_file()
    text = card.read_text(encoding="utf-8")
    assert "CC BY 4.0" in text and "Li, S. Yang" in text and "not the default model" in text
    pipe = LMDPipeline.from_pretrained(str(PRETRAINED / "lmd-synth3-tiny"))
    assert pipe.music_recipe == "beat41" and pipe.distillation is None


def test_the_demo_tells_which_models_were_trained_on_real_dancers():
    import pytest

    pytest.importorskip("gradio")
    from justlmd.demo import app

    assert app._model_note(PRETRAINED / "lmd-synth3-tiny") is app.NOTE_REAL
    assert app._model_note(PRETRAINED / "lmd-synth-tiny") is app.NOTE


def test_the_real_dancer_student_names_its_teacher_and_the_demo_pairs_them():
    from justlmd.pipelines import LMDPipeline
    from justlmd.pipelines.bundled import (
        DEFAULT_MODEL,
        FAST_MODEL,
        REAL_DANCER_FAST_MODEL,
        REAL_DANCER_MODEL,
        student_of,
    )

    card = REAL_DANCER_FAST_MODEL / "README.md"
    meta = _front_matter(card)
    assert meta["datasets"] == ["lmd-synth-3", "aist++"] and meta["base_model"] == REAL_DANCER_MODEL.name
    text = card.read_text(encoding="utf-8")
    assert "CC BY 4.0" in text and "Li, S. Yang" in text and "not the default model" in text
    pipe = LMDPipeline.from_pretrained(str(REAL_DANCER_FAST_MODEL))
    assert pipe.distillation["teacher"].endswith(REAL_DANCER_MODEL.name)
    # each bundled teacher comes with its own student; any other folder with none
    assert student_of(REAL_DANCER_MODEL) == REAL_DANCER_FAST_MODEL
    assert student_of(DEFAULT_MODEL) == FAST_MODEL
    assert student_of(REAL_DANCER_FAST_MODEL) is None and student_of(None) is None
