"""The JustLMD ``datasets`` builder, the Hub export and ``justlmd prepare``.

Every raw folder here is made in the test: fully synthetic songs (motion written with
``write_smplfull``, lyrics with ``write_lrc``, a generated WAV) so most tests run without
``../shared``, plus copies of the real sample's motion songs truncated to 20 s. The real sample
has no audio (not redistributable): those copies get a STAND-IN audio.wav (a generated tone and
click track), which is not the song and is only there so the builder has a track to cut.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

import datasets
import numpy as np
import pytest
import soundfile as sf
import torch
import yaml

from justlmd.cli import main as cli_main
from justlmd.lmd_dataset.core.easymocap import load_smplfull, write_smplfull
from justlmd.lmd_dataset.core.lyrics import LyricLine, LyricWord, parse_timestamp, read_lyrics, write_lrc
from justlmd.lmd_dataset.core.motion import Motion, smplfit_to_motion
from justlmd.lmd_dataset.core.music import load_audio, music_features
from justlmd.lmd_dataset.hub.builder import (
    BadSongError,
    JustLMD,
    assign_split,
    build_dataset,
    find_songs,
    is_validation_song,
)
from justlmd.lmd_dataset.hub.export import CITATION, FIELD_DOCS, export_to_hub_layout

FPS = 30


# ----------------------------------------------------------------------------------------------
# Raw folders made in the test


def _stand_in_audio(path: Path, seconds: float, sr: int, channels: int, seed: int = 0) -> None:
    """A STAND-IN track (220 Hz tone + 120 BPM clicks + a little noise), not any real song."""
    n = int(round(seconds * sr))
    t = np.arange(n) / sr
    rng = np.random.default_rng(seed)
    y = 0.15 * np.sin(2 * np.pi * (220 + 20 * seed) * t) + 0.01 * rng.standard_normal(n)
    y[(t % 0.5) < 0.01] += 0.5
    y = np.stack([y * (1 - 0.2 * c) for c in range(channels)], 1)
    sf.write(str(path), y.astype(np.float32), sr, subtype="PCM_16")


def _synthetic_motion(seconds: float, seed: int) -> Motion:
    t = np.arange(int(round(seconds * FPS))) / FPS
    poses = np.zeros((len(t), 72))
    poses[:, 1] = 0.3 * np.sin(2 * np.pi * t / 4 + seed)  # turning about y
    poses[:, 3 * 16 + 2] = -1.0 + 0.4 * np.sin(2 * np.pi * t)  # l_shoulder
    poses[:, 3 * 17 + 2] = 1.0 - 0.4 * np.sin(2 * np.pi * t)
    poses[:, 3 * 4] = 0.3 + 0.3 * np.sin(2 * np.pi * t)  # knees bounce
    poses[:, 3 * 5] = 0.3 + 0.3 * np.sin(2 * np.pi * t)
    trans = np.stack([0.2 * np.sin(t), 0.9 + 0.03 * np.sin(4 * np.pi * t), 0.1 * np.cos(t)], 1)
    return Motion(poses, trans, betas=np.linspace(-0.5, 0.5, 10))


def make_song(
    folder: Path,
    motion_seconds: float = 8.0,
    t0: float = 1.25,
    audio_seconds: float | None = None,
    sr: int = 18000,
    channels: int = 2,
    seed: int = 0,
    words: bool = False,
    motion_subdir: bool = False,
) -> Path:
    """A fully synthetic song folder in the release's layout (lyrics start at ``t0``)."""
    folder.mkdir(parents=True)
    motion_path = folder / ("output-smpl-3d/smplfull.json" if motion_subdir else "smplfull.json")
    motion_path.parent.mkdir(exist_ok=True)
    write_smplfull(motion_path, _synthetic_motion(motion_seconds, seed), tilt_deg=5.0)
    lines = [
        LyricLine("hands up high", t0, t0 + 1.8),
        LyricLine("spin around now", t0 + 2.0, t0 + 4.0),
        LyricLine("", t0 + 4.0, t0 + 4.6),  # a silence marker, as the release has
        LyricLine("clap clap", t0 + 5.3, t0 + 7.0),
        LyricLine("wave goodbye", t0 + 7.5, t0 + 9.0),
    ]
    if words:
        lines[0].words = [
            LyricWord("hands", t0, t0 + 0.6),
            LyricWord("up", t0 + 0.6, t0 + 1.1),
            LyricWord("high", t0 + 1.1, t0 + 1.8),
        ]
    write_lrc(folder / "lyrics.lrc", lines)
    from justlmd.lmd_dataset.core.lyrics import sliced_groups

    (folder / "sliced.json").write_text(json.dumps(sliced_groups(folder / "lyrics.lrc"), indent=4))
    if audio_seconds is None:
        audio_seconds = max(t0 + motion_seconds, t0 + 9.0) + 0.5
    _stand_in_audio(folder / "audio.wav", audio_seconds, sr, channels, seed)
    return folder


@pytest.fixture(scope="module")
def synth_raw(tmp_path_factory) -> Path:
    """Three synthetic songs: a 2020 song, an LMD-Synth-style song (Songs_Synth + synth.json
    sidecar, enhanced LRC word stamps) and a test song with its fit under output-smpl-3d/."""
    root = tmp_path_factory.mktemp("synth_raw")
    make_song(root / "Songs_2020" / "ToneA", motion_seconds=8.0, t0=1.25, seed=0)
    s = make_song(
        root / "Songs_Synth" / "ToneS", motion_seconds=7.0, t0=0.5, sr=16000, channels=1, seed=1, words=True
    )
    (s / "synth.json").write_text(json.dumps({"tempo": 120.0, "beats": [0.5, 1.0]}))
    make_song(root / "Songs_Test" / "ToneB", motion_seconds=6.0, t0=2.0, seed=2, motion_subdir=True)
    return root


@pytest.fixture(scope="module")
def real_raw(sample_motion_songs, tmp_path_factory) -> Path:
    """The real sample's motion songs, smplfull.json cut to the first 20 s, with STAND-IN audio
    long enough for every lyric line (the real audio is not available)."""
    root = tmp_path_factory.mktemp("real_raw")
    for k, src in enumerate(sample_motion_songs):
        dst = root / src.parent.name / src.name
        dst.mkdir(parents=True)
        for name in ("lyrics.lrc", "sliced.json"):
            shutil.copy(src / name, dst / name)
        motion = src / "smplfull.json"
        if not motion.is_file():
            motion = src / "output-smpl-3d" / "smplfull.json"
        data = json.loads(motion.read_text())
        keys = sorted(data)[: 20 * FPS]
        (dst / "smplfull.json").write_text(json.dumps({key: data[key] for key in keys}))
        last = max(ln.start for ln in read_lyrics(dst / "lyrics.lrc"))
        _stand_in_audio(dst / "audio.wav", last + 2.0, 8000, 1, seed=k)
    return root


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hf_cache")


def _build(root: Path, config: str, cache: Path, **kwargs) -> datasets.DatasetDict:
    return build_dataset(root, config, cache_dir=cache, force=True, **kwargs)


@pytest.fixture(scope="module")
def synth_songs(synth_raw, cache):
    return _build(synth_raw, "songs", cache, validation_songs=["ToneS"])


@pytest.fixture(scope="module")
def synth_clips(synth_raw, cache):
    return _build(synth_raw, "clips", cache, validation_songs=["ToneS"])


@pytest.fixture(scope="module")
def real_songs(real_raw, cache):
    return _build(real_raw, "songs", cache)


def _rows(dd: datasets.DatasetDict) -> list[dict]:
    return [r for split in dd for r in dd[split].with_format("numpy")]


def _folder(root: Path, song_id: str) -> Path:
    return next(root.glob(f"Songs_*/{song_id}"))


def _motion_path(folder: Path) -> Path:
    p = folder / "smplfull.json"
    return p if p.is_file() else folder / "output-smpl-3d" / "smplfull.json"


def _check_song_rows(root: Path, dd: datasets.DatasetDict) -> None:
    rows = _rows(dd)
    folders = sorted(p for p in root.glob("Songs_*/*") if p.is_dir())
    assert sorted(r["id"] for r in rows) == sorted(p.name for p in folders)  # one row per song
    for r in rows:
        folder = _folder(root, r["id"])
        frames = json.loads(_motion_path(folder).read_text())
        assert r["num_frames"] == len(frames)
        assert r["motion"].shape == (len(frames), 151) and r["motion"].dtype == np.float32
        assert r["poses"].shape == (len(frames), 72) and r["trans"].shape == (len(frames), 3)
        assert r["betas"].shape == (10,)
        assert r["fps"] == FPS
        assert r["group"] == folder.parent.name.removeprefix("Songs_")
        info = sf.info(str(folder / "audio.wav"))
        assert r["audio_duration"] == pytest.approx(info.frames / info.samplerate)
        lines = read_lyrics(folder / "lyrics.lrc", duration=info.frames / info.samplerate)
        assert list(r["lyrics"]) == [{"text": ln.text, "start": ln.start, "end": ln.end} for ln in lines]
        assert list(r["words"]) == [
            {"text": w.text, "start": w.start, "end": w.end} for ln in lines for w in (ln.words or [])
        ]
        # Frame 0 is the first LRC timestamp on the audio clock.
        first = parse_timestamp(
            re.search(r"^\[(\d+:\d+\.\d+)\]", (folder / "lyrics.lrc").read_text(), re.M)[1]
        )
        assert r["motion_offset"] == pytest.approx(first, abs=1e-9)
        # One source of truth: exactly the easymocap conversion and Motion.features().
        m = smplfit_to_motion(load_smplfull(_motion_path(folder)))
        np.testing.assert_array_equal(r["motion"], m.features())
        np.testing.assert_array_equal(r["poses"], m.poses)


# ----------------------------------------------------------------------------------------------
# songs


def test_songs_rows_match_raw_files(synth_raw, synth_songs):
    _check_song_rows(synth_raw, synth_songs)
    rows = {r["id"]: r for r in _rows(synth_songs)}
    assert rows["ToneS"]["synthetic"] and rows["ToneS"]["group"] == "Synth"
    assert not rows["ToneA"]["synthetic"] and not rows["ToneB"]["synthetic"]
    assert [w["text"] for w in rows["ToneS"]["words"]] == ["hands", "up", "high"]
    assert len(rows["ToneA"]["words"]) == 0


def test_real_sample_songs_match_their_files(real_raw, real_songs):
    _check_song_rows(real_raw, real_songs)
    for r in _rows(real_songs):
        assert r["num_frames"] == 20 * FPS and not r["synthetic"]
        assert r["group"] in ("2020", "2022")
        # The canonical world: pelvis above a ground at y = 0, y-up.
        assert 0.5 < float(np.median(r["trans"][:, 1])) < 1.3


def test_splits_deterministic_and_test_group(synth_raw, synth_songs, cache):
    assert {split: list(synth_songs[split]["id"]) for split in synth_songs} == {
        "train": ["ToneA"],
        "validation": ["ToneS"],
        "test": ["ToneB"],
    }
    # Hash rule: deterministic, about the asked share, and the test group always wins.
    ids = [f"song{k}" for k in range(4000)]
    picks = [is_validation_song(i, 0.1) for i in ids]
    assert picks == [is_validation_song(i, 0.1) for i in ids]
    assert 0.08 < np.mean(picks) < 0.12
    songs, problems = find_songs(synth_raw)
    assert not problems
    test_song = next(s for s in songs if s.song_id == "ToneB")
    assert assign_split(test_song, validation_fraction=0.99) == "test"
    assert assign_split(test_song, validation_songs=["ToneB"]) == "test"
    expected = {
        s.song_id: ("validation" if is_validation_song(s.song_id, 0.5) else "train")
        for s in songs
        if s.group != "Test"
    }
    dd = _build(synth_raw, "songs", cache, validation_fraction=0.5)
    got = {r["id"]: split for split in dd for r in dd[split] if split != "test"}
    assert got == expected
    # Empty splits are omitted, not exported empty.
    dd = _build(synth_raw, "songs", cache, validation_fraction=0.0)
    assert sorted(dd) == ["test", "train"]
    with pytest.raises(ValueError, match="validation_songs not found.*Nope"):
        _build(synth_raw, "songs", cache, validation_songs=["Nope"])


def test_torch_format(synth_songs, synth_clips):
    row = synth_songs["train"].with_format("torch")[0]
    assert row["motion"].dtype == torch.float32 and row["motion"].shape == (240, 151)
    assert row["poses"].shape == (240, 72) and row["trans"].dtype == torch.float32
    batch = synth_clips["train"].with_format("torch")[:2]
    assert batch["motion"].shape == (2, 150, 151) and batch["motion"].dtype == torch.float32
    assert batch["music"].shape == (2, 150, 35) and batch["music"].dtype == torch.float32
    # Stored as int32; datasets' torch formatter widens every integer array to int64.
    assert synth_clips["train"].features["line_index"].feature.dtype == "int32"
    assert batch["line_index"].shape == (2, 150) and batch["line_index"].dtype == torch.int64


# ----------------------------------------------------------------------------------------------
# clips and sliced


def _song_music(folder: Path, offset: float, frames: int) -> np.ndarray:
    """The whole track's features (its first t0 mod 1/30 s dropped so a frame centre falls on t0)."""
    y, sr = load_audio(folder / "audio.wav", mono=False)
    k = int(np.floor(offset * FPS + 1e-9))
    full = music_features(y[:, int(round((offset - k / FPS) * sr)) :], sr)
    assert full.shape[0] >= k + frames
    return full[k : k + frames]


def _check_windows(root: Path, songs: datasets.DatasetDict, rows: list[dict], frames: int | None) -> None:
    by_id = {r["id"]: r for r in _rows(songs)}
    music = {}
    for c in rows:
        song = by_id[c["song_id"]]
        n = int(c["num_frames"])
        f0 = int(c["start_frame"])
        if frames is not None:
            assert n == frames and c["motion"].shape == (frames, 151) and c["music"].shape == (frames, 35)
        assert c["start"] == pytest.approx(song["motion_offset"] + f0 / FPS)
        np.testing.assert_array_equal(c["motion"], song["motion"][f0 : f0 + n])
        if c["song_id"] not in music:
            music[c["song_id"]] = _song_music(
                _folder(root, c["song_id"]), song["motion_offset"], song["num_frames"]
            )
        # Music is computed once on the whole song and sliced.
        np.testing.assert_allclose(c["music"], music[c["song_id"]][f0 : f0 + n], atol=1e-5)
        # Lyrics are the song's lines inside the window, relative to its first frame.
        for ln in c["lyrics"]:
            assert 0 <= ln["start"] < ln["end"] <= n / FPS + 1e-9 and ln["text"]
        idx = np.asarray(c["line_index"])
        assert idx.shape == (n,) and np.issubdtype(idx.dtype, np.integer)
        for f in range(n):
            t_abs = c["start"] + f / FPS
            sung = [
                ln for ln in song["lyrics"] if ln["text"] and ln["start"] - 1e-9 <= t_abs < ln["end"] - 1e-9
            ]
            if idx[f] < 0:
                assert not sung, (c["song_id"], f0, f)
            else:
                line = c["lyrics"][idx[f]]
                assert line["start"] - 1e-9 <= f / FPS < line["end"]
                assert sung and sung[-1]["text"] == line["text"]


def test_clips_windows_shapes_music_lyrics(synth_raw, synth_songs, synth_clips):
    rows = _rows(synth_clips)
    _check_windows(synth_raw, synth_songs, rows, 150)
    by_song = {}
    for r in rows:
        by_song.setdefault(r["song_id"], []).append(int(r["start_frame"]))
    for s in _rows(synth_songs):
        assert by_song[s["id"]] == list(range(0, s["num_frames"] - 150 + 1, 15))
    # Independent of how the features are computed: the stand-in's clicks (every 0.5 s from 0 s)
    # fall on frames 0, 15, 30, ... of ToneB (t0 = 2 s); its onset peaks must trail them by 0-2
    # frames (librosa's centred envelope lags about one frame), never lead.
    clicks = np.arange(0, 400, 15)
    for r in (r for r in rows if r["song_id"] == "ToneB"):
        peaks = r["start_frame"] + np.flatnonzero(r["music"][:, 33] > 0)
        assert peaks.size >= 8
        lag = peaks[:, None] - clicks[None, :]
        assert ((lag >= 0) & (lag <= 2)).any(1).mean() >= 0.9
    assert any((np.asarray(r["line_index"]) >= 0).any() for r in rows)
    assert any((np.asarray(r["line_index"]) < 0).any() for r in rows)


def test_clip_audio_is_the_matching_excerpt(synth_raw, synth_clips):
    row = synth_clips["train"][3]  # ToneA, start frame 45
    y, sr = load_audio(_folder(synth_raw, "ToneA") / "audio.wav", mono=False)
    dec = row["audio"].get_all_samples()
    got = dec.data.numpy()
    assert dec.sample_rate == sr and got.shape == (2, int(round(5.0 * sr)))
    a = int(round(row["start"] * sr))
    np.testing.assert_allclose(got, y[:, a : a + got.shape[1]], atol=2 / 32768)


def test_clips_config_parameters(synth_raw, cache):
    dd = _build(
        synth_raw, "clips", cache, clip_frames=60, stride_frames=45, clip_audio=False, validation_fraction=0.0
    )
    assert dd["train"].features["motion"].shape == (60, 151) and "audio" not in dd["train"].features
    starts = [r["start_frame"] for r in dd["test"]]  # ToneB: 180 frames
    assert starts == [0, 45, 90]
    with pytest.raises(ValueError, match="stride_frames"):
        JustLMD(config_name="clips", data_dir=str(synth_raw), cache_dir=str(cache), stride_frames=0)


def _check_sliced(root: Path, songs: datasets.DatasetDict, sliced: datasets.DatasetDict) -> None:
    rows = _rows(sliced)
    by_id = {r["id"]: r for r in _rows(songs)}
    for song_id, song in by_id.items():
        groups = json.loads((_folder(root, song_id) / "sliced.json").read_text())
        inside = [
            (k, v)
            for k, v in groups.items()
            if 0 <= round((parse_timestamp(k) - song["motion_offset"]) * FPS) < song["num_frames"]
        ]
        got = [(r["key"], r["text"]) for r in rows if r["song_id"] == song_id]
        assert got == inside and got
        for r in (r for r in rows if r["song_id"] == song_id):
            assert r["num_frames"] == min(180, song["num_frames"] - r["start_frame"])
            assert r["start"] == pytest.approx(parse_timestamp(r["key"]), abs=0.5 / FPS)
    _check_windows(root, songs, rows, None)


def test_sliced_reproduces_sliced_json(synth_raw, synth_songs, cache):
    _check_sliced(synth_raw, synth_songs, _build(synth_raw, "sliced", cache, validation_songs=["ToneS"]))


def test_sliced_on_real_sample(real_raw, real_songs, cache):
    _check_sliced(real_raw, real_songs, _build(real_raw, "sliced", cache))


# ----------------------------------------------------------------------------------------------
# Hub export


def _assert_same_rows(a: datasets.Dataset, b, n: int) -> None:
    rows_b = list(b)
    assert len(rows_b) == n
    for ra, rb in zip(a, rows_b):
        assert ra.keys() == rb.keys()
        for k in ra:
            if k == "audio":
                xa = ra[k].get_all_samples()
                xb = rb[k].get_all_samples()
                assert xa.sample_rate == xb.sample_rate
                np.testing.assert_array_equal(xa.data.numpy(), xb.data.numpy())
            else:
                assert ra[k] == rb[k], k


@pytest.mark.parametrize("config", ["songs", "clips"])
def test_hub_export_load_dataset_roundtrip(synth_songs, synth_clips, tmp_path, config):
    dd = synth_songs if config == "songs" else synth_clips
    out = tmp_path / "hub"
    export_to_hub_layout(dd, out, config, max_shard_size="600KB", progress=False)
    shards = sorted(p.name for p in (out / "data").iterdir())
    assert all(p.startswith(tuple(dd)) and p.endswith(".parquet") and "-of-" in p for p in shards)
    if config == "clips":
        n = sum(1 for p in shards if p.startswith("train-"))
        assert n > 1 and f"train-{n - 1:05d}-of-{n:05d}.parquet" in shards  # sharded by size
    card = (out / "README.md").read_text()
    meta = yaml.safe_load(card.split("---")[1])
    assert meta["configs"][0]["config_name"] == config and meta["license"] == "mit"
    assert {d["split"] for d in meta["configs"][0]["data_files"]} == set(dd)
    assert datasets.Features._from_yaml_list(meta["dataset_info"]["features"]) == dd["train"].features
    for column in dd["train"].features:
        assert f"`{column}`" in card and column in FIELD_DOCS
    assert CITATION in card and "y-up" in card and "pelvis" in card
    assert "SYNTHETIC" in card  # ToneS is an LMD-Synth-style song

    loaded = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "c"))
    streamed = datasets.load_dataset(str(out), streaming=True)
    assert sorted(loaded) == sorted(dd) == sorted(streamed)
    for split in dd:
        assert loaded[split].features == dd[split].features
        assert streamed[split].features == dd[split].features
        _assert_same_rows(dd[split], loaded[split], len(dd[split]))
        _assert_same_rows(dd[split], streamed[split], len(dd[split]))
    t = loaded["train"].with_format("torch")[0]["motion"]
    assert t.dtype == torch.float32 and t.shape[-1] == 151


def test_hub_export_real_card_not_synthetic(real_songs, tmp_path):
    out = export_to_hub_layout(real_songs, tmp_path / "hub", "songs", progress=False)
    card = (out / "README.md").read_text()
    assert "SYNTHETIC" not in card
    loaded = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "c"))
    for split in real_songs:
        assert loaded[split]["num_frames"] == real_songs[split]["num_frames"]
        assert loaded[split]["lyrics"] == real_songs[split]["lyrics"]


# ----------------------------------------------------------------------------------------------
# Bad input


@pytest.fixture
def one_song(tmp_path) -> Path:
    root = tmp_path / "raw"
    make_song(root / "Songs_2021" / "Bad", motion_seconds=3.0, t0=1.0, audio_seconds=11.0, seed=3)
    return root


def _build_songs(root: Path, tmp_path: Path, **kwargs):
    return _build(root, "songs", tmp_path / "cache", **kwargs)


def _edit_frames(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))  # json writes NaN as the NaN token, which json.load reads


@pytest.mark.parametrize("missing", ["audio.wav", "lyrics.lrc", "smplfull.json"])
def test_missing_file_names_song_and_file(one_song, tmp_path, missing):
    (one_song / "Songs_2021" / "Bad" / missing).unlink()
    # A song without audio builds by default (the public release): only require_audio refuses it.
    kwargs = {"require_audio": True} if missing == "audio.wav" else {}
    with pytest.raises(BadSongError, match=rf"song 'Bad'.*{missing}.*missing") as info:
        _build_songs(one_song, tmp_path, **kwargs)
    assert info.value.song == "Bad" and info.value.file.name == missing


def test_sliced_needs_sliced_json(one_song, tmp_path):
    (one_song / "Songs_2021" / "Bad" / "sliced.json").unlink()
    assert len(_build_songs(one_song, tmp_path)["train"]) == 1  # songs does not read it
    with pytest.raises(BadSongError, match=r"song 'Bad'.*sliced\.json"):
        _build(one_song, "sliced", tmp_path / "cache")


def test_frame_gap_names_song_file_and_frame(one_song, tmp_path):
    _edit_frames(one_song / "Songs_2021" / "Bad" / "smplfull.json", lambda d: d.pop("000040"))
    with pytest.raises(BadSongError, match=r"song 'Bad'.*smplfull\.json.*frame 000040 is missing"):
        _build_songs(one_song, tmp_path)


def test_nan_names_song_file_and_frame(one_song, tmp_path):
    def poison(d):
        d["000017"]["annots"][0]["Th"][0][1] = float("nan")

    _edit_frames(one_song / "Songs_2021" / "Bad" / "smplfull.json", poison)
    with pytest.raises(BadSongError, match=r"song 'Bad'.*smplfull\.json.*frame 000017.*'Th'.*NaN"):
        _build_songs(one_song, tmp_path)


def test_short_audio_names_song_and_file(one_song, tmp_path):
    # 12 s of frames from t0 = 1 s need 13 s of audio; the track lasts 11 s.
    write_smplfull(one_song / "Songs_2021" / "Bad" / "smplfull.json", _synthetic_motion(12.0, 0))
    with pytest.raises(BadSongError, match=r"song 'Bad'.*audio\.wav.*shorter than the motion.*13\.000 s"):
        _build_songs(one_song, tmp_path)


def test_lyrics_beyond_audio_names_song_file_and_line(one_song, tmp_path):
    lrc = one_song / "Songs_2021" / "Bad" / "lyrics.lrc"
    lrc.write_text(lrc.read_text() + "[00:12.500] after the end\n")
    with pytest.raises(BadSongError, match=r"song 'Bad'.*lyrics\.lrc.*line 6.*beyond the audio"):
        _build_songs(one_song, tmp_path)


def test_skip_bad_songs(one_song, tmp_path, caplog):
    make_song(one_song / "Songs_2021" / "Good", motion_seconds=2.0, t0=0.5, seed=4)
    make_song(one_song / "Songs_2022" / "NoLyrics", motion_seconds=2.0, seed=5)
    (one_song / "Songs_2022" / "NoLyrics" / "lyrics.lrc").unlink()
    _edit_frames(one_song / "Songs_2021" / "Bad" / "smplfull.json", lambda d: d.pop("000010"))
    # The only test song is bad too: the test split is left out, not returned empty.
    make_song(one_song / "Songs_Test" / "BadTest", motion_seconds=2.0, seed=6, audio_seconds=9.6)
    (one_song / "Songs_Test" / "BadTest" / "lyrics.lrc").write_text("[00:01.000] hi\n[00:09.900] late\n")
    with caplog.at_level(logging.WARNING, logger="justlmd.lmd_dataset.hub.builder"):
        builder = JustLMD(
            config_name="songs",
            data_dir=str(one_song),
            cache_dir=str(tmp_path / "c"),
            skip_bad_songs=True,
            validation_fraction=0.0,
        )
        builder.download_and_prepare()
    dd = builder.as_dataset()
    assert list(dd) == ["train"] and list(dd["train"]["id"]) == ["Good"]
    assert sorted(s for s, _ in builder.skipped) == ["Bad", "BadTest", "NoLyrics"]
    assert "skipping song 'Bad'" in caplog.text and "000010" in caplog.text and "lyrics.lrc" in caplog.text
    assert "skipping song 'BadTest'" in caplog.text and "line 2" in caplog.text


def test_cache_follows_raw_edits(one_song, tmp_path):
    first = build_dataset(one_song, "songs", cache_dir=tmp_path / "c")  # cached, not forced
    again = build_dataset(one_song, "songs", cache_dir=tmp_path / "c")
    assert again["train"].cache_files == first["train"].cache_files  # reused
    lrc = one_song / "Songs_2021" / "Bad" / "lyrics.lrc"
    lrc.write_text(lrc.read_text().replace("clap clap", "stomp stomp"))
    edited = build_dataset(one_song, "songs", cache_dir=tmp_path / "c")
    assert "stomp stomp" in [ln["text"] for ln in edited["train"][0]["lyrics"]]


def test_no_songs_is_a_clear_error(tmp_path):
    (tmp_path / "empty" / "Songs_2020").mkdir(parents=True)
    with pytest.raises(ValueError, match="no song folders found"):
        _build_songs(tmp_path / "empty", tmp_path)
    with pytest.raises(ValueError, match="needs data_dir"):
        JustLMD(config_name="songs", cache_dir=str(tmp_path / "c")).download_and_prepare()


# ----------------------------------------------------------------------------------------------
# justlmd prepare


def test_prepare_cli_builds_and_exports(synth_raw, tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli_main(
        [
            "prepare",
            "--raw",
            str(synth_raw),
            "--out",
            str(out),
            "--config",
            "songs",
            "--validation-songs",
            "ToneS",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "train" in text and "validation" in text and "test" in text and "rows" in text
    ds = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "c"))
    assert {s: len(d) for s, d in ds.items()} == {"train": 1, "validation": 1, "test": 1}
    # An existing, non-empty --out is refused before building.
    assert cli_main(["prepare", "--raw", str(synth_raw), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_failed_prepare_leaves_no_output(one_song, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    _edit_frames(one_song / "Songs_2021" / "Bad" / "smplfull.json", lambda d: d.pop("000005"))
    assert cli_main(["prepare", "--raw", str(one_song), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "song 'Bad'" in err and "smplfull.json" in err and "000005" in err
    error = [ln for ln in err.splitlines() if ln.startswith("justlmd prepare: error:")]
    assert len(error) == 1 and error[0].endswith(
        "(pass --skip-bad-songs to skip bad songs and build the rest)"
    )
    assert not out.exists()

    # A failure in the middle of the export (after shards were written) leaves nothing either.
    write_smplfull(one_song / "Songs_2021" / "Bad" / "smplfull.json", _synthetic_motion(3.0, 0))
    import justlmd.lmd_dataset.hub.export as hub

    def broken_card(*args, **kwargs):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(hub, "dataset_card", broken_card)
    with pytest.raises(RuntimeError, match="simulated"):
        cli_main(["prepare", "--raw", str(one_song), "--out", str(out)])
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]  # no temp folder left
