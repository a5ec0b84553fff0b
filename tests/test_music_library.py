"""justlmd.lmd_dataset.ingest.music_library: beat-grid loading/validation, manifest round trip, track list,
and (when scripts/fetch_music.sh has been run) the fetched library in data/music."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset import music_library as ml

REPO = Path(__file__).resolve().parents[1]
MUSIC = Path(os.environ.get("JUSTLMD_MUSIC_DIR", REPO / "data" / "music"))


def _grid(**over) -> dict:
    g = {
        "beats": [0.5, 1.0, 1.5, 2.0, 2.5],
        "downbeats": [0.5, 2.5],
        "tempo": 120.0,
        "source_package": "pkg",
        "licence": "Expat",
        "chart": "notes.mid",
        "offset_s": 0.0,
        "estimated": False,
    }
    g.update(over)
    return g


def _write(d: Path, content) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / "beats.json"
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    return p


def test_load_beat_grid_ok(tmp_path):
    _write(tmp_path / "song", _grid(tempo=120, beats=[0, 0.5, 1.0], downbeats=[0]))
    g = ml.load_beat_grid(tmp_path / "song")
    assert g["beats"] == [0.0, 0.5, 1.0] and all(isinstance(t, float) for t in g["beats"])
    assert g["tempo"] == 120.0 and g["estimated"] is False
    assert ml.load_beat_grid(tmp_path / "song" / "beats.json")["licence"] == "Expat"


@pytest.mark.parametrize(
    "over, field",
    [
        ({"beats": [1.0, 0.5, 2.0]}, "beats"),
        ({"beats": [0.5, "x", 2.0]}, "beats"),
        ({"beats": [-1.0, 0.5]}, "beats"),
        ({"beats": "0.5 1.0"}, "beats"),
        ({"beats": [0.5]}, "beats"),
        ({"downbeats": [0.7]}, "downbeats"),
        ({"tempo": 0}, "tempo"),
        ({"tempo": "fast"}, "tempo"),
        ({"licence": ""}, "licence"),
        ({"offset_s": float("nan")}, "offset_s"),
        ({"estimated": "no"}, "estimated"),
    ],
)
def test_load_beat_grid_bad_field(tmp_path, over, field):
    p = _write(tmp_path, _grid(**over))
    with pytest.raises(ValueError) as e:
        ml.load_beat_grid(tmp_path)
    assert str(p) in str(e.value) and repr(field) in str(e.value)


def test_load_beat_grid_missing_field_and_bad_json(tmp_path):
    g = _grid()
    del g["chart"]
    p = _write(tmp_path / "a", g)
    with pytest.raises(ValueError, match=r"'chart' is missing") as e:
        ml.load_beat_grid(p)
    assert str(p) in str(e.value)
    _write(tmp_path / "b", "{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        ml.load_beat_grid(tmp_path / "b")
    _write(tmp_path / "c", "[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        ml.load_beat_grid(tmp_path / "c")
    with pytest.raises(FileNotFoundError):
        ml.load_beat_grid(tmp_path / "none")


def test_manifest_round_trip_and_list_tracks(tmp_path):
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "pkg__a.ogg").write_bytes(b"")
    (tmp_path / "train" / "notes.txt").write_text("not audio")
    _write(tmp_path / "test" / "pkg__s", _grid())
    (tmp_path / "test" / "empty").mkdir()
    files = [
        {
            "path": "train/pkg__a.ogg",
            "split": "train",
            "source_package": "pkg",
            "package_version": "1-1",
            "licence": {"name": "GPL-2+", "copyright_file": "x"},
            "duration_s": 61.5,
            "tempo_librosa": 123.0,
        },
        {
            "path": "test/pkg__s/audio.ogg",
            "split": "test",
            "source_package": "pkg",
            "package_version": "1-1",
            "licence": {"name": "Expat", "copyright_file": "y"},
            "duration_s": 100.0,
        },
    ]
    ml.write_manifest(tmp_path, reversed(files), note="n")
    m = ml.read_manifest(tmp_path)
    assert m["files"] == sorted(files, key=lambda f: f["path"]) and m["note"] == "n"
    assert ml.list_tracks(tmp_path, "train") == [tmp_path / "train" / "pkg__a.ogg"]
    assert ml.list_tracks(tmp_path, "test") == [tmp_path / "test" / "pkg__s"]
    assert ml.list_tracks(tmp_path / "nowhere", "train") == []
    with pytest.raises(ValueError):
        ml.list_tracks(tmp_path, "val")
    bad = json.loads((tmp_path / "manifest.json").read_text())
    del bad["files"][0]["licence"]
    (tmp_path / "manifest.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="licence"):
        ml.read_manifest(tmp_path)


def test_track_list_in_repo_is_well_formed():
    rows = ml.read_track_list(REPO / "scripts" / "music_tracks.txt")
    train = [r for r in rows if r["split"] == "train"]
    test = [r for r in rows if r["split"] == "test"]
    assert len(train) >= 30 and len(test) >= 6
    names = [ml.train_name(r["package"], r["path"]) for r in train]
    assert len(set(names)) == len(names)
    # train and test never share a package
    assert not {r["package"] for r in train} & {r["package"] for r in test}
    assert all(r["licence"] for r in rows)


def test_song_ini_delay_and_chart_grid(tmp_path):
    pretty_midi = pytest.importorskip("pretty_midi")
    (tmp_path / "song.ini").write_text("[song]\nname = x\ndelay = 250\n")
    assert ml.read_song_ini_delay(tmp_path / "song.ini") == pytest.approx(0.25)
    assert ml.read_song_ini_delay(tmp_path / "missing.ini") == 0.0
    pm = pretty_midi.PrettyMIDI(initial_tempo=120.0)
    pm.time_signature_changes.append(pretty_midi.TimeSignature(3, 4, 0.0))
    inst = pretty_midi.Instrument(0)
    inst.notes.append(pretty_midi.Note(100, 60, 0.0, 9.0))
    pm.instruments.append(inst)
    pm.write(str(tmp_path / "notes.mid"))
    g = ml.chart_beat_grid(tmp_path / "notes.mid", offset_s=0.25, duration_s=6.0)
    assert g["tempo"] == pytest.approx(120.0)
    assert g["beats"][:3] == pytest.approx([0.25, 0.75, 1.25])
    assert g["downbeats"][:2] == pytest.approx([0.25, 1.75])  # 3/4: every third beat
    assert max(g["beats"]) <= 6.0


def test_f_measure():
    ref = np.arange(5, 20, 0.5)
    assert ml._f_measure(ref, ref + 0.03) == pytest.approx(1.0)
    assert ml._f_measure(ref, ref + 0.25) == 0.0


# ---- the fetched library (bash scripts/fetch_music.sh) -------------------------------------

needs_music = pytest.mark.skipif(
    not (MUSIC / "manifest.json").is_file(), reason=f"{MUSIC} not fetched (bash scripts/fetch_music.sh)"
)


@needs_music
def test_fetched_manifest_matches_files():
    m = ml.read_manifest(MUSIC)
    train = [f for f in m["files"] if f["split"] == "train"]
    test = [f for f in m["files"] if f["split"] == "test"]
    assert len(train) >= 30 and len(test) >= 6
    assert sum(f["duration_s"] for f in train) >= 60 * 60
    for f in m["files"]:
        assert (MUSIC / f["path"]).exists(), f["path"]
        assert (MUSIC / f["licence"]["copyright_file"]).is_file()
        assert f["package_version"] != "unknown"
    for f in train:
        assert f["duration_s"] >= 30 and f["tempo_librosa"] > 0
    assert len(ml.list_tracks(MUSIC, "train")) == len(train)


@needs_music
def test_fetched_beat_grids():
    songs = ml.list_tracks(MUSIC, "test")
    assert len(songs) >= 6
    tempi = set()
    for d in songs:
        g = ml.load_beat_grid(d)
        assert g["estimated"] is False and (d / g["chart"]).exists() and (d / "audio.ogg").exists()
        ibi = np.diff(g["beats"])
        assert np.allclose(ibi, 60.0 / g["tempo"], rtol=0.02)  # these charts have one tempo
        tempi.add(round(g["tempo"]))
        # the chart's notes line up with the guitar stem within 0.1 s
        assert abs(g["verification"]["chart_notes_lag_s"]) < 0.1
    assert len(tempi) >= 5
