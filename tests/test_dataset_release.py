"""The public release without audio, one dataset folder with all configs, and the Hub push.

Raw folders are made in the test (``test_builder.make_song``: synthetic motion, lyrics and a
generated STAND-IN tone track) or copied from the real sample under ``../shared`` (skipped when
absent). The real sample has no audio, like the public release: its copies here stay without
audio. Everything runs offline; the Hub push is checked through the calls ``HfApi`` receives
(its methods are replaced in the test), never against the network.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import datasets
import numpy as np
import pytest
import yaml
from test_builder import FPS, make_song

from justlmd.cli import main as cli_main
from justlmd.lmd_dataset.core.lyrics import read_lyrics
from justlmd.lmd_dataset.hub.builder import (
    build_dataset,
    cache_fingerprint,
    clips_features,
    sliced_features,
    songs_features,
)


def _raw_with_and_without_audio(root: Path) -> Path:
    """Songs_2020/ToneA with audio, Songs_2021/Mute without (its audio.wav removed), and a test
    song Songs_Test/ToneT with audio."""
    make_song(root / "Songs_2020" / "ToneA", motion_seconds=8.0, t0=1.25, seed=0)
    make_song(root / "Songs_2021" / "Mute", motion_seconds=7.0, t0=0.5, seed=1)
    (root / "Songs_2021" / "Mute" / "audio.wav").unlink()
    make_song(root / "Songs_Test" / "ToneT", motion_seconds=6.0, t0=2.0, seed=2)
    return root


@pytest.fixture(scope="module")
def mixed_raw(tmp_path_factory) -> Path:
    return _raw_with_and_without_audio(tmp_path_factory.mktemp("mixed") / "raw")


def _sample_copy(sample_dir: Path, dst_root: Path, seconds: float = 20.0, lyrics_only: int = 2) -> Path:
    """A copy of the real sample's motion songs (smplfull.json cut to ``seconds``) and of
    ``lyrics_only`` of its lyrics-only folders, all without audio, as the public release has them."""
    motion_songs = sorted(p.parent for p in sample_dir.glob("Songs_*/*/smplfull.json"))
    if not motion_songs:
        pytest.skip("no smplfull.json in the sample")
    for src in motion_songs:
        dst = dst_root / src.parent.name / src.name
        dst.mkdir(parents=True)
        for name in ("lyrics.lrc", "sliced.json"):
            shutil.copy(src / name, dst / name)
        data = json.loads((src / "smplfull.json").read_text())
        keys = sorted(data)[: int(seconds * FPS)]
        (dst / "smplfull.json").write_text(json.dumps({k: data[k] for k in keys}))
    others = sorted(
        p.parent for p in sample_dir.glob("Songs_*/*/lyrics.lrc") if not (p.parent / "smplfull.json").exists()
    )
    for src in others[:lyrics_only]:
        shutil.copytree(src, dst_root / src.parent.name / src.name)
    return dst_root


# ----------------------------------------------------------------------------------------------
# Builder: audio optional


def test_song_without_audio_builds_every_config(mixed_raw, tmp_path):
    cache = tmp_path / "cache"
    songs = build_dataset(mixed_raw, "songs", cache_dir=cache, validation_fraction=0.0)
    clips = build_dataset(mixed_raw, "clips", cache_dir=cache, validation_fraction=0.0, stride_frames=30)
    sliced = build_dataset(mixed_raw, "sliced", cache_dir=cache, validation_fraction=0.0)
    # The typed features are the builder's, audio column included, with or without audio.
    assert songs["train"].features == songs_features()
    assert clips["train"].features == clips_features()
    assert sliced["train"].features == sliced_features()
    rows = {r["id"]: r for r in songs["train"]}
    assert rows["Mute"]["has_audio"] is False and rows["Mute"]["audio"] is None
    assert rows["Mute"]["audio_duration"] is None
    assert rows["Mute"]["num_frames"] == 7 * FPS and np.asarray(rows["Mute"]["motion"]).shape == (210, 151)
    assert rows["ToneA"]["has_audio"] is True and rows["ToneA"]["audio_duration"] > 8.0
    # Without audio the lyrics are read without an audio length to clip the last line to.
    lrc = mixed_raw / "Songs_2021" / "Mute" / "lyrics.lrc"
    assert rows["Mute"]["lyrics"] == [
        {"text": ln.text, "start": ln.start, "end": ln.end} for ln in read_lyrics(lrc, duration=None)
    ]
    assert rows["Mute"]["lyrics"] != [
        {"text": ln.text, "start": ln.start, "end": ln.end} for ln in read_lyrics(lrc, duration=9.0)
    ]

    mute = clips["train"].filter(lambda r: r["song_id"] == "Mute")
    tone = clips["train"].filter(lambda r: r["song_id"] == "ToneA")
    assert len(mute) == len(range(0, 210 - 150 + 1, 30)) and len(tone) > 0
    for r in mute:
        assert r["has_audio"] is False and r["audio"] is None and r["music"] is None
        assert len(r["line_index"]) == 150 and np.asarray(r["motion"]).shape == (150, 151)
    for r in tone.with_format("numpy"):
        assert r["has_audio"] and np.isfinite(r["music"]).all() and r["music"].shape == (150, 35)
    # With the numpy format the missing music is NaN, never zeros that could pass for silence.
    assert np.isnan(mute.with_format("numpy")[0]["music"]).all()

    sl = [r for r in sliced["train"] if r["song_id"] == "Mute"]
    assert sl and all(not r["has_audio"] and r["audio"] is None for r in sl)
    assert all(r["has_audio"] for r in sliced["train"] if r["song_id"] != "Mute")


def test_rows_without_audio_equal_rows_with_audio_apart_from_audio(tmp_path):
    """Removing the audio changes only the audio columns (and music), not motion or lyrics."""
    with_audio = tmp_path / "a"
    make_song(with_audio / "Songs_2020" / "S", motion_seconds=7.0, t0=0.5, seed=1)
    without = tmp_path / "b"
    shutil.copytree(with_audio, without)
    (without / "Songs_2020" / "S" / "audio.wav").unlink()
    kw = {"cache_dir": tmp_path / "c", "validation_fraction": 0.0, "stride_frames": 30}
    a = build_dataset(with_audio, "clips", **kw)["train"]
    b = build_dataset(without, "clips", **kw)["train"]
    assert len(a) == len(b) > 0
    for ra, rb in zip(a, b):
        for k in ra:
            if k in ("audio", "music", "has_audio"):
                continue
            assert ra[k] == rb[k], k
        assert ra["has_audio"] and not rb["has_audio"]


def test_require_audio_refuses_or_skips(mixed_raw, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli_main(["prepare", "--raw", str(mixed_raw), "--out", str(out), "--require-audio"]) == 2
    err = capsys.readouterr().err
    assert "song 'Mute'" in err and "audio.wav" in err and "missing" in err and "--skip-bad-songs" in err
    assert not out.exists()
    rc = cli_main(
        ["prepare", "--raw", str(mixed_raw), "--out", str(out), "--require-audio", "--skip-bad-songs"]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "skipped 1 bad song" in text and "Mute" in text and "no audio.wav" not in text
    ds = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "c"))
    ids = [i for split in ds.values() for i in split["id"]]
    assert sorted(ids) == ["ToneA", "ToneT"] and all(v for split in ds.values() for v in split["has_audio"])
    assert "AUDIO MISSING" not in (out / "README.md").read_text()


def test_adding_audio_later_rebuilds_the_cache(tmp_path):
    raw = tmp_path / "raw"
    song = make_song(raw / "Songs_2020" / "Late", motion_seconds=6.0, t0=1.0, seed=4)
    audio = tmp_path / "late.wav"
    shutil.move(song / "audio.wav", audio)
    kw = {"cache_dir": tmp_path / "c", "validation_fraction": 0.0, "stride_frames": 30}
    before = cache_fingerprint(raw)
    first = build_dataset(raw, "clips", **kw)["train"]  # cached, not forced
    assert not any(first["has_audio"]) and first[0]["music"] is None
    assert build_dataset(raw, "clips", **kw)["train"].cache_files == first.cache_files  # reused
    shutil.copy(audio, song / "audio.wav")  # the audio arrives later (ingest --audio writes it too)
    assert cache_fingerprint(raw) != before
    again = build_dataset(raw, "clips", **kw)["train"]
    assert again.cache_files != first.cache_files
    assert all(again["has_audio"]) and np.isfinite(again.with_format("numpy")[0]["music"]).all()


# ----------------------------------------------------------------------------------------------
# justlmd prepare --config all: one folder, three configs


@pytest.fixture(scope="module")
def all_export(mixed_raw, tmp_path_factory):
    """``justlmd prepare --config all --out <parent>/justlmd`` on the mixed raw folder."""
    parent = tmp_path_factory.mktemp("export")
    out = parent / "justlmd"
    args = ["prepare", "--raw", str(mixed_raw), "--out", str(out), "--config", "all"]
    args += ["--stride-frames", "30", "--validation-songs", "Mute", "--max-shard-size", "400KB"]
    assert cli_main(args) == 0
    return out


def test_prepare_all_writes_one_folder_with_three_configs(all_export, mixed_raw, tmp_path, capsys):
    files = sorted(p.relative_to(all_export).as_posix() for p in all_export.rglob("*") if p.is_file())
    assert "README.md" in files
    assert {f.split("/")[0] for f in files if f.endswith(".parquet")} == {"songs", "clips", "sliced"}
    card = (all_export / "README.md").read_text()
    meta = yaml.safe_load(card.split("---")[1])
    configs = {c["config_name"]: c for c in meta["configs"]}
    assert list(configs) == ["songs", "clips", "sliced"] and configs["songs"].get("default") is True
    for name, c in configs.items():
        assert {d["split"]: d["path"] for d in c["data_files"]} == {
            s: f"{name}/{s}-*" for s in ("train", "validation", "test")
        }
        assert any(f.startswith(f"{name}/train-") for f in files)
    assert len([f for f in files if f.startswith("clips/train-")]) > 1  # sharded by size
    infos = {i["config_name"]: i for i in meta["dataset_info"]}
    assert datasets.Features._from_yaml_list(infos["clips"]["features"]) == clips_features()
    assert datasets.Features._from_yaml_list(infos["songs"]["features"]) == songs_features()
    # The card says which songs have no audio, and the three tables list every column.
    assert "AUDIO MISSING" in card and "1 of 3 songs have no audio" in card and "`Mute`" in card
    assert "### `clips`" in card and "### `sliced`" in card and "`has_audio`" in card
    # huggingface_hub reads the same configs from the card (offline parse).
    from huggingface_hub import DatasetCard

    hub_card = DatasetCard.load(all_export / "README.md")
    assert [c["config_name"] for c in hub_card.data.configs] == ["songs", "clips", "sliced"]

    built = build_dataset(
        mixed_raw, "clips", cache_dir=tmp_path / "c", stride_frames=30, validation_songs=["Mute"]
    )
    # Run from the folder above it, load_dataset("justlmd", "clips") finds the folder (inside
    # the repository the `justlmd` package folder would shadow it: the README says so).
    cwd = os.getcwd()
    os.chdir(all_export.parent)
    try:
        clips = datasets.load_dataset("justlmd", "clips", cache_dir=str(tmp_path / "hf"))
        default = datasets.load_dataset("justlmd", cache_dir=str(tmp_path / "hf"))
        sliced = datasets.load_dataset("justlmd", "sliced", streaming=True)
    finally:
        os.chdir(cwd)
    assert {s: len(d) for s, d in clips.items()} == {s: len(d) for s, d in built.items()}
    for split in built:
        assert clips[split].features == built[split].features
        assert isinstance(clips[split].features["audio"], datasets.Audio)
        assert isinstance(clips[split].features["music"], datasets.Array2D)
        assert clips[split]["song_id"] == built[split]["song_id"]
        np.testing.assert_array_equal(
            np.asarray(clips[split].with_format("numpy")["motion"]),
            np.asarray(built[split].with_format("numpy")["motion"]),
        )
    assert list(default["validation"]["id"]) == ["Mute"] and default["validation"][0]["audio"] is None
    tone = next(r for r in clips["train"] if r["has_audio"])
    ref = next(r for r in built["train"] if r["has_audio"])
    a, b = tone["audio"].get_all_samples(), ref["audio"].get_all_samples()
    assert a.sample_rate == b.sample_rate == 18000
    np.testing.assert_array_equal(a.data.numpy(), b.data.numpy())
    assert sliced["validation"].features == sliced_features()
    assert next(iter(sliced["validation"]))["has_audio"] is False


def test_prepare_all_summary_names_songs_without_audio(mixed_raw, tmp_path, capsys):
    out = tmp_path / "justlmd"
    rc = cli_main(
        ["prepare", "--raw", str(mixed_raw), "--out", str(out), "--config", "all", "--stride-frames", "60"]
    )
    assert rc == 0
    text = capsys.readouterr().out
    for name in ("config 'songs'", "config 'clips'", "config 'sliced'"):
        assert name in text
    assert "1 of 3 songs have no audio.wav" in text and "Mute" in text
    assert f"datasets.load_dataset({out.name!r}, 'clips')" in text


def test_prepare_all_on_the_real_sample_without_audio(sample_dir, tmp_path, capsys):
    """The public release's situation: motion + lyrics, no audio; lyrics-only folders are bad."""
    raw = _sample_copy(sample_dir, tmp_path / "raw")
    out = tmp_path / "up" / "justlmd"
    args = ["prepare", "--raw", str(raw), "--out", str(out), "--config", "all", "--stride-frames", "60"]
    assert cli_main(args) == 2
    err = capsys.readouterr().err
    assert "smplfull.json" in err and "missing" in err and "audio.wav" not in err
    assert cli_main([*args, "--skip-bad-songs"]) == 0
    text = capsys.readouterr().out
    motion_songs = sorted(p.parent.name for p in raw.glob("Songs_*/*/smplfull.json"))
    assert f"{len(motion_songs)} of {len(motion_songs)} songs have no audio.wav" in text
    card = (out / "README.md").read_text()
    assert "No song in this build has audio" in card and "SYNTHETIC" not in card
    cwd = os.getcwd()
    os.chdir(out.parent)
    try:
        loaded = {
            c: datasets.load_dataset("justlmd", c, cache_dir=str(tmp_path / "hf"))
            for c in ("songs", "clips", "sliced")
        }
    finally:
        os.chdir(cwd)
    ids = sorted(i for d in loaded["songs"].values() for i in d["id"])
    assert ids == motion_songs
    for d in loaded["songs"].values():
        assert all(n == 20 * FPS for n in d["num_frames"]) and not any(d["has_audio"])
    clips = [r for d in loaded["clips"].values() for r in d]
    assert len(clips) == len(motion_songs) * len(range(0, 600 - 150 + 1, 60))
    assert all(r["audio"] is None and r["music"] is None for r in clips)
    assert any(r["lyrics"] for r in clips)
    sliced = [r for d in loaded["sliced"].values() for r in d]
    assert sliced and all(not r["has_audio"] and r["text"] for r in sliced)


# ----------------------------------------------------------------------------------------------
# --push-to-hub, --dry-run


class _FakeHub:
    """Records the HfApi calls; any other network use fails the test (HF_HUB_OFFLINE=1)."""

    def __init__(self, monkeypatch):
        from huggingface_hub import HfApi

        self.calls: list[tuple[str, tuple, dict]] = []
        hub = self

        def create_repo(self, repo_id, **kwargs):
            hub.calls.append(("create_repo", (repo_id,), kwargs))
            from huggingface_hub import RepoUrl

            return RepoUrl(f"https://huggingface.co/datasets/{repo_id}")

        def upload_folder(self, **kwargs):
            hub.calls.append(("upload_folder", (), kwargs))
            from huggingface_hub import CommitInfo

            return CommitInfo(
                commit_url=f"https://huggingface.co/datasets/{kwargs['repo_id']}/commit/abc",
                commit_message=kwargs.get("commit_message") or "",
                commit_description="",
                oid="abc",
            )

        monkeypatch.setattr(HfApi, "create_repo", create_repo)
        monkeypatch.setattr(HfApi, "upload_folder", upload_folder)


def _local_files(folder: Path) -> dict[str, int]:
    return {
        p.relative_to(folder).as_posix(): p.stat().st_size
        for p in folder.rglob("*")
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)
    }


def test_push_existing_export_calls_create_repo_and_upload_folder(all_export, tmp_path, monkeypatch, capsys):
    from huggingface_hub.utils import filter_repo_objects
    from huggingface_hub.utils._paths import DEFAULT_IGNORE_PATTERNS

    folder = tmp_path / "justlmd"
    shutil.copytree(all_export, folder)
    (folder / ".cache" / "huggingface").mkdir(parents=True)
    (folder / ".cache" / "huggingface" / "upload.lock").write_text("x")  # never uploaded
    (folder / ".DS_Store").write_text("x")
    hub = _FakeHub(monkeypatch)
    assert cli_main(["prepare", "--out", str(folder), "--push-to-hub", "org/justlmd", "--private"]) == 0
    assert [c[0] for c in hub.calls] == ["create_repo", "upload_folder"]
    _, args, kwargs = hub.calls[0]
    assert args == ("org/justlmd",) and kwargs["repo_type"] == "dataset"
    assert kwargs["private"] is True and kwargs["exist_ok"] is True
    up = hub.calls[1][2]
    assert up["repo_id"] == "org/justlmd" and up["repo_type"] == "dataset"
    assert Path(up["folder_path"]) == folder and up["delete_patterns"] == ["*.parquet"]
    # What huggingface_hub's own filter keeps from the folder with these patterns is exactly
    # the export's files: README.md and every shard, nothing hidden.
    on_disk = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())
    kept = sorted(
        filter_repo_objects(
            on_disk, allow_patterns=up["allow_patterns"], ignore_patterns=DEFAULT_IGNORE_PATTERNS
        )
    )
    assert kept == sorted(_local_files(folder)) and "README.md" in kept
    assert {k.split("/")[0] for k in kept if k.endswith(".parquet")} == {"songs", "clips", "sliced"}
    text = capsys.readouterr().out
    assert "pushed" in text and "load_dataset('org/justlmd', 'clips')" in text


def test_build_and_push_and_dry_run(mixed_raw, tmp_path, monkeypatch, capsys):
    hub = _FakeHub(monkeypatch)
    out = tmp_path / "justlmd"
    base = [
        "prepare",
        "--raw",
        str(mixed_raw),
        "--out",
        str(out),
        "--config",
        "clips",
        "--stride-frames",
        "60",
    ]
    assert cli_main([*base, "--push-to-hub", "org/justlmd-clips", "--dry-run"]) == 0
    assert hub.calls == []  # no network in a dry run
    text = capsys.readouterr().out
    files = _local_files(out)
    assert set(files) == {"README.md", *(f for f in files if f.startswith("data/"))} and len(files) >= 3
    for path, size in files.items():
        assert f"{size}  {path}" in text  # every file with its size
    assert f"would upload {len(files)} files" in text and "nothing was uploaded" in text
    # Same build, pushed: the files listed are exactly those handed to upload_folder.
    assert cli_main([*base, "--overwrite", "--push-to-hub", "org/justlmd-clips"]) == 0
    assert [c[0] for c in hub.calls] == ["create_repo", "upload_folder"]
    assert hub.calls[0][2]["private"] is False
    assert sorted(hub.calls[1][2]["allow_patterns"]) == sorted(_local_files(out))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--dry-run"], "go with --push-to-hub"),
        (["--push-to-hub", "a/b/c"], "not a valid repo id"),
        (["--push-to-hub", "org/x", "--no-raw"], "not a `justlmd prepare` export"),
        (["--no-raw"], "--raw is required"),
    ],
)
def test_prepare_push_errors(mixed_raw, tmp_path, monkeypatch, capsys, args, message):
    hub = _FakeHub(monkeypatch)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("not an export")
    raw = [] if "--no-raw" in args else ["--raw", str(mixed_raw)]
    rest = [a for a in args if a != "--no-raw"]
    assert cli_main(["prepare", *raw, "--out", str(out), "--overwrite", *rest]) == 2
    assert message in capsys.readouterr().err
    assert hub.calls == [] and (out / "notes.txt").is_file()  # refused before building or pushing


# ----------------------------------------------------------------------------------------------
# Training on motion + lyrics only


def _drop_music_calls(trainer) -> list:
    """Record the ``drop_music`` flags of every denoiser call."""
    calls: list = []

    def hook(module, args, kwargs):
        calls.append(kwargs["drop_music"].detach().cpu().clone())

    trainer.model.register_forward_pre_hook(hook, with_kwargs=True)
    return calls


def test_training_without_any_audio_uses_the_null_music_condition(tmp_path):
    from test_training import _cfg, _losses

    from justlmd.pipelines.training import Trainer

    raw = tmp_path / "raw"
    for k, name in enumerate(("MuteA", "MuteB")):
        make_song(raw / "Songs_2020" / name, motion_seconds=8.0, t0=0.5 + k, seed=k)
        (raw / "Songs_2020" / name / "audio.wav").unlink()
    trainer = Trainer(_cfg(tmp_path / "run", raw, tmp_path / "cache", max_steps=3), show_progress=False)
    trainer.setup()
    ws = trainer.train_set
    assert len(ws) == 8 and not ws.has_music.any() and not ws.music.any()
    # No window has audio: the neutral (identity) music normaliser, not one fitted on zeros.
    norm = trainer.music_normalizer
    assert not bool(norm.fitted)
    assert norm.data_min.eq(-1).all() and norm.data_max.eq(1).all()
    calls = _drop_music_calls(trainer)
    trainer.train()
    assert len(calls) >= 3 and all(bool(c.all()) for c in calls)  # training steps and final sampling
    assert all(np.isfinite(_losses(tmp_path / "run")))


def test_training_on_mixed_audio_fits_music_only_where_it_exists(mixed_raw, tmp_path):
    import torch
    from test_training import _cfg

    from justlmd.pipelines.training import Trainer

    trainer = Trainer(_cfg(tmp_path / "run", mixed_raw, tmp_path / "cache", max_steps=1), show_progress=False)
    trainer.setup()
    ws = trainer.train_set
    have, lack = np.flatnonzero(ws.has_music), np.flatnonzero(~ws.has_music)
    assert len(have) and len(lack) and sorted({ws.song_ids[i] for i in lack}) == ["Mute"]
    assert not ws.music[lack].any() and np.isfinite(ws.music).all()
    flat = ws.music[have].reshape(-1, ws.music.shape[-1])
    np.testing.assert_allclose(trainer.music_normalizer.data_min.numpy(), flat.min(0), rtol=1e-6)
    np.testing.assert_allclose(trainer.music_normalizer.data_max.numpy(), flat.max(0), rtol=1e-6)
    calls = _drop_music_calls(trainer)
    gen = torch.Generator().manual_seed(0)
    trainer._loss(trainer._tensors(ws, lack[:4]), gen, train=False)
    trainer._loss(trainer._tensors(ws, have[:4]), gen, train=False)
    assert bool(calls[0].all()) and not bool(calls[1].any())  # null music only where there is none
    trainer.cfg.drop_music_prob = 0.0
    idx = np.concatenate([lack[:2], have[:2]])
    trainer._loss(trainer._tensors(ws, idx), gen, train=True)
    assert calls[2].tolist() == [True, True, False, False]


def test_trains_a_few_steps_on_the_real_sample_without_audio(sample_dir, tmp_path):
    from test_training import _cfg, _losses

    from justlmd.pipelines.training import Trainer

    raw = _sample_copy(sample_dir, tmp_path / "raw", seconds=20.0, lyrics_only=0)
    first = sorted(raw.glob("Songs_*/*"))[1:]
    for extra in first:
        shutil.rmtree(extra)  # one song keeps the test quick
    trainer = Trainer(_cfg(tmp_path / "run", raw, tmp_path / "cache", max_steps=3), show_progress=False)
    trainer.setup()
    assert not trainer.train_set.synthetic and not trainer.train_set.has_music.any()
    assert (trainer.train_set.text_ids >= 0).any()  # real timed lyrics reach the windows
    trainer.train()
    assert all(np.isfinite(_losses(tmp_path / "run")))


def test_evaluation_refuses_songs_without_audio(mixed_raw, tmp_path, monkeypatch):
    """Evaluation generates from the music: a clear error, not a TypeError on audio None."""
    import justlmd.lmd_dataset.hub.builder as builder
    from justlmd.pipelines.evaluation import load_songs

    real = builder.build_dataset
    monkeypatch.setattr(
        builder,
        "build_dataset",
        lambda *a, **k: real(*a, cache_dir=tmp_path / "c", validation_fraction=0.0, **k),
    )
    with pytest.raises(ValueError, match=r"without audio\.wav \(Mute\)"):
        load_songs(mixed_raw, "train")
    assert [r["id"] for r in load_songs(mixed_raw, "test")] == ["ToneT"]
