"""scripts/mix_lmd_synth.py: two LMD-Synth folders as one training folder, the main folder's test
recordings kept out of the added songs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import mix_lmd_synth  # noqa: E402


def _song(folder: Path, split: str, name: str, recording: str | None) -> None:
    d = folder / split / name
    d.mkdir(parents=True)
    meta = {"synthetic": True, "recording": {"file": recording} if recording else None}
    (d / "synth.json").write_text(json.dumps(meta), encoding="utf-8")


def _folders(tmp_path: Path) -> tuple[Path, Path]:
    main, add = tmp_path / "synth3", tmp_path / "synth2"
    _song(main, "Songs_Synth", "rec0001", "a.ogg")
    _song(main, "Songs_Synth", "synth0002", None)
    _song(main, "Songs_Test", "rec0003", "held.ogg")
    (main / "manifest.json").write_text(
        json.dumps({"generator": "lmd-synth-3", "dancers": {}}), encoding="utf-8"
    )
    _song(add, "Songs_Synth", "rec0010", "held.ogg")  # the main test split's recording
    for i in range(4):
        _song(add, "Songs_Synth", f"synth00{20 + i}", None)
    _song(add, "Songs_Test", "rec0099", "other.ogg")
    return main, add


def test_mix_links_both_training_sets_and_keeps_the_test_recordings_unheard(tmp_path):
    main, add = _folders(tmp_path)
    out = tmp_path / "mix"
    info = mix_lmd_synth.mix(main, add, out)
    train = sorted(p.name for p in (out / "Songs_Synth").iterdir())
    assert train == [
        "mix_synth0020",
        "mix_synth0021",
        "mix_synth0022",
        "mix_synth0023",
        "rec0001",
        "synth0002",
    ]
    assert sorted(p.name for p in (out / "Songs_Test").iterdir()) == ["rec0003"]  # the main folder's only
    assert (out / "Songs_Synth" / "mix_synth0020").resolve() == (add / "Songs_Synth" / "synth0020").resolve()
    assert info["left_out_for_the_test_split"] == ["rec0010"] and info["added_train_songs"] == 4
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["generator"] == "lmd-synth-3" and manifest["mixed"]["added_train_songs"] == 4


def test_max_added_and_clear_errors(tmp_path, capsys):
    main, add = _folders(tmp_path)
    info = mix_lmd_synth.mix(main, add, tmp_path / "two", max_added=2)
    assert info["added_train_songs"] == 2
    assert sorted(
        p.name for p in (tmp_path / "two" / "Songs_Synth").iterdir() if p.name.startswith("mix_")
    ) == [
        "mix_synth0020",
        "mix_synth0022",
    ]  # evenly spaced
    with pytest.raises(SystemExit, match="already exists"):
        mix_lmd_synth.mix(main, add, tmp_path / "two")
    with pytest.raises(SystemExit, match="no Songs_Test"):
        mix_lmd_synth.mix(add / "Songs_Synth", add, tmp_path / "three")
    with pytest.raises(SystemExit):
        mix_lmd_synth.main(
            ["--main", str(main), "--add", str(add), "--out", str(tmp_path / "four"), "--max-added", "0"]
        )
    assert "--max-added must be at least 1" in capsys.readouterr().err
