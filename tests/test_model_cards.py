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
