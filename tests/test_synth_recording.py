"""LMD-Synth on real recordings (``justlmd synth --music``): beat/bar/section/loudness estimates,
the plan built from them, the song folder written, and bad recordings skipped with a reason.

A MIDI-rendered LMD-Synth song stands in for a recording (its exact beats are known); it is
written as a mono Ogg Vorbis file so the decoder path of real downloads is exercised."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from justlmd.lmd_dataset.core.metrics import beat_f_measure, beat_lock
from justlmd.lmd_dataset.synth import music as sm
from justlmd.lmd_dataset.synth.recording import (
    UnusableRecording,
    analyse_recording,
    find_recordings,
    plan_from_recording,
)

TEMPO = 112.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, sm.SongPlan]:
    d = tmp_path_factory.mktemp("rec")
    plan = sm.plan_song(np.random.default_rng(5), 45.0, tempo=TEMPO)
    wav = d / "song.wav"
    sm.render_song(plan, wav)
    y, sr = sf.read(str(wav), always_2d=True)
    ogg = d / "music" / "pack" / "song.ogg"
    ogg.parent.mkdir(parents=True)
    sf.write(str(ogg), y.mean(axis=1), sr, format="OGG", subtype="VORBIS")
    return ogg, plan


def test_analysis_finds_the_beats_bars_sections_and_loudness(recording):
    path, truth = recording
    a = analyse_recording(path)
    assert a.tempo == pytest.approx(TEMPO, rel=0.03)
    # The tracker marks beats one frame late (onset envelope latency, justlmd.lmd_dataset.core.music).
    ref = truth.beat_times()
    ref = ref[(ref > a.beats[0] - 0.1) & (ref < a.beats[-1] + 0.1)]
    assert beat_f_measure(a.beats - 1 / 30, ref) > 0.9
    d = np.min(np.abs(a.downbeats[:, None] - 1 / 30 - truth.downbeat_times()[None]), axis=1)
    assert np.mean(d < 0.07) > 0.8
    # Sections tile the bars in order.
    starts = [s for _, s, _ in a.sections]
    assert starts[0] == 0 and sum(n for _, _, n in a.sections) == a.num_bars
    assert starts == sorted(starts)
    assert {n for n, _, _ in a.sections} & {"verse", "chorus", "bridge"}
    assert a.energy.shape == a.beats.shape and a.energy.min() >= 0 and a.energy.max() <= 1


def test_plan_from_recording_is_on_the_estimated_grid(recording):
    path, _ = recording
    a = analyse_recording(path)
    plan = plan_from_recording(a)
    assert plan.source == "recording" and plan.num_beats == len(a.beats) - 1
    np.testing.assert_allclose(plan.beat_times(), a.beats[:-1])
    k = np.linspace(-2, plan.num_beats + 2, 97)
    np.testing.assert_allclose(plan.beat_phase(plan.beat_time_array(k)), k, atol=1e-9)
    assert plan.duration == pytest.approx(a.duration)
    assert plan.sections[-1].end == pytest.approx(a.beats[-1])


def test_song_folder_from_a_recording(recording, tmp_path):
    from justlmd.lmd_dataset.synth.generate import generate_song

    path, _ = recording
    out = tmp_path / "rec0000"
    summary = generate_song(out, seed=3, duration_s=0.0, recording=path, recording_info={"licence": "X"})
    truth = json.loads((out / "synth.json").read_text())
    assert truth["source"] == "recording" and truth["estimated"] is True
    assert truth["recording"] == {"file": "song.ogg", "licence": "X"} and truth["music"] is None
    assert summary["keyword_lines"] > 0
    info = sf.info(str(out / "audio.wav"))
    assert (info.samplerate, info.channels, info.subtype) == (18000, 2, "PCM_16")
    # The dance moves on the beats it was choreographed to.
    from justlmd.lmd_dataset.core.easymocap import load_smplfull
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion

    joints = smplfit_to_motion(load_smplfull(out / "smplfull.json")).joints()
    beats = (np.asarray(truth["beats"]) - truth["t0"]) * 30.0
    assert beat_lock(joints, beats) > 0.6


def test_dataset_mixes_midi_and_recordings_and_skips_bad_files(recording, tmp_path):
    from justlmd.lmd_dataset.synth.generate import generate_dataset

    path, _ = recording
    music = path.parent.parent
    (music / "broken.mp3").write_text("not audio at all")
    sf.write(str(music / "silent.wav"), np.zeros(22050 * 20, np.float32), 22050)
    clicks = np.zeros(22050 * 12, np.float32)  # one click only: no tempo
    clicks[1000:1100] = 0.5
    sf.write(str(music / "one_click.flac"), clicks, 22050)
    (music / "manifest.json").write_text(
        json.dumps({"files": [{"path": "pack/song.ogg", "source_package": "pkg", "licence": "CC-BY-SA-3.0"}]})
    )
    res = generate_dataset(
        tmp_path / "set", hours=30 / 3600, seed=1, min_seconds=30, max_seconds=30, test_fraction=0.0,
        music_dir=music, progress=False,
    )  # fmt: skip
    reasons = {Path(s["file"]).name: s["reason"] for s in res["skipped"]}
    assert set(reasons) == {"broken.mp3", "silent.wav", "one_click.flac"}
    assert "broken.mp3" in reasons["broken.mp3"] and "cannot decode" in reasons["broken.mp3"]
    assert "silent" in reasons["silent.wav"]
    assert "tempo" in reasons["one_click.flac"] or "pulse" in reasons["one_click.flac"]
    sources = sorted(s["source"] for s in res["songs"])
    assert sources == ["midi", "recording"]
    manifest = json.loads((tmp_path / "set" / "manifest.json").read_text())
    rec = [s for s in manifest["songs"] if s["source"] == "recording"][0]
    assert rec["source_package"] == "pkg" and rec["licence"] == "CC-BY-SA-3.0"
    assert len(manifest["skipped"]) == 3
    readme = (tmp_path / "set" / "README.md").read_text()
    assert "real recordings" in readme and "`pkg`: CC-BY-SA-3.0" in readme and "synthetic" in readme


def test_unusable_recordings_raise_with_the_file(tmp_path):
    p = tmp_path / "quiet.wav"
    sf.write(str(p), np.zeros(22050 * 15, np.float32), 22050)
    with pytest.raises(UnusableRecording, match="quiet.wav: silent"):
        analyse_recording(p)
    short = tmp_path / "short.wav"
    sf.write(str(short), np.random.default_rng(0).standard_normal(22050 * 3).astype(np.float32) * 0.1, 22050)
    with pytest.raises(UnusableRecording, match="short.wav: too short"):
        analyse_recording(short)
    with pytest.raises(FileNotFoundError, match="--music folder not found"):
        find_recordings(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no recordings found"):
        find_recordings(tmp_path / "empty")


def test_cli_reports_a_missing_music_folder(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "justlmd.cli", "synth", "--out", str(tmp_path / "o"), "--music", str(tmp_path / "x")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2
    assert "--music folder not found" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "manifest.json").exists()
