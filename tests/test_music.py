"""Music features (EDGE baseline, 35-d at 30 fps) and audio loading."""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
import soundfile as sf

from lmd_dataset.music import (
    BEAT,
    CHROMA,
    FPS,
    HOP,
    MFCC,
    MUSIC_DIM,
    MUSIC_SR,
    ONSET_ENV,
    ONSET_PEAK,
    beat_frames,
    load_audio,
    music_features,
    num_music_frames,
)


def click_track(
    sr: int, seconds: float, bpm: float, first: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Short decaying noise bursts (30 ms, 5 ms decay) every beat from ``first`` seconds on."""
    rng = np.random.default_rng(seed)
    y = np.zeros(int(round(sr * seconds)), dtype=np.float32)
    n = int(0.03 * sr)
    burst = (0.8 * rng.standard_normal(n) * np.exp(-np.arange(n) / (0.005 * sr))).astype(np.float32)
    clicks = np.arange(first, seconds - 0.05, 60.0 / bpm)
    for c in clicks:
        i = int(round(c * sr))
        y[i : i + n] += burst[: len(y) - i]
    return y, clicks


@pytest.fixture(scope="module")
def clicks_120():
    y, clicks = click_track(22050, 6.0, 120.0, first=0.5)
    return y, clicks, music_features(y, 22050)


def test_constants_tile_35_columns():
    assert MUSIC_SR == 15360 == FPS * HOP and MUSIC_DIM == 35
    cols = [ONSET_ENV, MFCC, CHROMA, ONSET_PEAK, BEAT]
    assert [s.stop - s.start for s in cols] == [1, 20, 12, 1, 1]
    assert (
        all(a.stop == b.start for a, b in zip(cols, cols[1:])) and cols[0].start == 0 and cols[-1].stop == 35
    )


def test_shape_dtype_finite_and_onehots(clicks_120):
    y, _, f = clicks_120
    assert f.shape == (180, 35) and f.dtype == np.float32
    assert np.isfinite(f).all()
    for col in (ONSET_PEAK, BEAT):
        assert set(np.unique(f[:, col])) <= {0.0, 1.0}
    assert f[:, ONSET_ENV].min() >= 0.0
    assert f[:, CHROMA].min() >= 0.0 and f[:, CHROMA].max() <= 1.0 + 1e-6  # CENS is L2-normalised


@pytest.mark.parametrize("sr,seconds", [(22050, 2.0), (44100, 1.37), (15360, 2.0), (8000, 1.51)])
def test_frame_count_is_floor_duration_times_30(sr, seconds):
    n = int(round(sr * seconds))
    y = np.random.default_rng(1).standard_normal(n).astype(np.float32) * 0.1
    f = music_features(y, sr)
    assert f.shape == (math.floor(n * 30 / sr + 1e-9), 35) == (num_music_frames(n, sr), 35)


def test_beats_land_on_clicks_120_bpm(clicks_120):
    # Clicks every 0.5 s (15 frames) from 0.5 s; every click is checked, none excluded.
    _, clicks, f = clicks_120
    beats = np.flatnonzero(f[:, BEAT])
    assert len(beats) >= 0.9 * len(clicks)
    dist = np.array([np.min(np.abs(beats - c * FPS)) for c in clicks])
    assert np.mean(dist <= 1.0 + 1e-6) >= 0.9, dist
    # The spacing is the tempo: 15 frames.
    assert np.median(np.diff(beats)) == 15
    # Onset peaks also find each click.
    peaks = np.flatnonzero(f[:, ONSET_PEAK])
    assert all(np.min(np.abs(peaks - c * FPS)) <= 1.0 + 1e-6 for c in clicks)


@pytest.mark.parametrize("phase_frames", [0.0, 0.33, 0.67, 0.83])
def test_beat_lag_off_grid_is_bounded(phase_frames):
    """Clicks between frame centres. EDGE's recipe (librosa ``onset_strength(center=True)``)
    reports a sharp onset about one frame late: measured here the beats trail the clicks by
    0.17-1.17 frames depending on the phase and never precede them. At a 0.83-frame phase the
    lag is 1.17 frames, so "within one frame" holds on the frame grid (test above) but not at
    every phase; this bound is what the BAS metric and the model inherit."""
    y, clicks = click_track(22050, 6.0, 120.0, first=0.5 + phase_frames / FPS, seed=2)
    beats = beat_frames(y, 22050)
    assert beats.dtype == np.int64
    lag = np.array([beats[np.argmin(np.abs(beats - c * FPS))] - c * FPS for c in clicks])
    assert np.mean((lag >= -1e-6) & (lag < 1.5)) >= 0.9, lag
    assert np.median(np.diff(beats)) == 15


def test_beat_frames_match_beat_column(clicks_120):
    y, _, f = clicks_120
    assert np.array_equal(beat_frames(y, 22050), np.flatnonzero(f[:, BEAT]))


def test_stereo_layouts_equal_mono_mean(clicks_120):
    y, _, f = clicks_120
    stereo = np.stack([y, 0.5 * y])  # (2, N)
    f_cn = music_features(stereo, 22050)
    f_nc = music_features(stereo.T, 22050)
    ref = music_features(0.75 * y, 22050)
    np.testing.assert_allclose(f_cn, ref, atol=1e-4)
    np.testing.assert_allclose(f_nc, ref, atol=1e-4)


def test_num_frames_crop_and_pad(clicks_120):
    y, _, f = clicks_120
    cropped = music_features(y, 22050, num_frames=100)
    np.testing.assert_array_equal(cropped, f[:100])
    padded = music_features(y, 22050, num_frames=200)
    assert padded.shape == (200, 35)
    np.testing.assert_array_equal(padded[:180], f)
    assert (padded[180:, BEAT] == 0).all() and (padded[180:, ONSET_PEAK] == 0).all()
    np.testing.assert_array_equal(padded[180:, MFCC], np.repeat(f[-1:, MFCC], 20, axis=0))


def test_silence_is_finite():
    f = music_features(np.zeros(22050, dtype=np.float32), 22050)
    assert f.shape == (30, 35) and np.isfinite(f).all() and f[:, BEAT].sum() == 0


@pytest.mark.parametrize(
    "audio,sr,needle",
    [
        (np.zeros(0, np.float32), 22050, "empty"),
        (np.array([0.0, np.nan] * 5000, np.float32), 22050, "NaN"),
        (np.full(5000, np.inf, np.float32), 22050, "NaN or infinite"),
        (np.zeros(500, np.float32), 22050, "too short"),
        (np.zeros((3, 3, 3000), np.float32), 22050, "shape"),
        (np.zeros((20, 3000), np.float32), 22050, "channels"),
        (np.zeros(30000, np.float32), 0, "sample rate"),
        (np.zeros(30000, np.complex64), 22050, "real numeric"),
    ],
)
def test_bad_arrays(audio, sr, needle):
    with pytest.raises(ValueError, match=needle):
        music_features(audio, sr)


# ---------------------------------------------------------------------------------------------
# load_audio


def test_load_wav_mono_stereo_resample(tmp_path):
    sr = 22050
    t = np.arange(sr) / sr
    left, right = np.sin(2 * np.pi * 440 * t), 0.5 * np.sin(2 * np.pi * 220 * t)
    path = tmp_path / "tone.wav"
    sf.write(path, np.stack([left, right], axis=1), sr, subtype="FLOAT")
    y, got_sr = load_audio(path)
    assert got_sr == sr and y.shape == (sr,) and y.dtype == np.float32
    np.testing.assert_allclose(y, (left + right) / 2, atol=1e-6)
    y2, _ = load_audio(str(path), mono=False)
    assert y2.shape == (2, sr)
    y3, sr3 = load_audio(path, sr=MUSIC_SR)
    assert sr3 == MUSIC_SR and abs(y3.shape[0] - MUSIC_SR) <= 1


def test_load_audio_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.wav"):
        load_audio(tmp_path / "nope.wav")
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.wav.*empty"):
        load_audio(empty)
    no_frames = tmp_path / "noframes.wav"
    sf.write(no_frames, np.zeros((0, 1)), 22050)
    with pytest.raises(ValueError, match=r"noframes\.wav.*empty"):
        load_audio(no_frames)
    nan = tmp_path / "nan.wav"
    sf.write(nan, np.array([0.0, np.nan, 0.1] * 100), 22050, subtype="FLOAT")
    with pytest.raises(ValueError, match=r"nan\.wav.*NaN"):
        load_audio(nan)
    garbage = tmp_path / "garbage.wav"
    garbage.write_bytes(b"this is not audio at all" * 50)
    with pytest.raises(ValueError, match=r"garbage\.wav: cannot decode audio") as err:
        load_audio(garbage)
    # a text file renamed .wav: each decoder says why (audioread's error has no message of its
    # own: its type is named), the path is named once, and the user is told what to check
    msg = str(err.value)
    assert "audioread: )" not in msg and re.search(r"audioread: \w", msg), msg
    assert msg.count(str(garbage)) == 1 and msg.endswith("is it really an audio file (wav, mp3, ogg, flac)?")


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed")
def test_load_audio_falls_back_to_audioread(tmp_path):
    # AAC in .m4a: libsndfile cannot read it, audioread (ffmpeg) can.
    src = tmp_path / "src.wav"
    sf.write(src, 0.3 * np.sin(2 * np.pi * 330 * np.arange(11025) / 11025), 11025)
    m4a = tmp_path / "clip.m4a"
    subprocess.run(
        ["ffmpeg", "-loglevel", "error", "-y", "-i", str(src), "-c:a", "aac", str(m4a)],
        check=True,
        timeout=60,
    )
    with pytest.raises(sf.LibsndfileError):
        sf.read(m4a)
    y, sr = load_audio(m4a)
    assert sr == 11025 and y.ndim == 1 and abs(y.shape[0] - 11025) < 3000 and np.abs(y).max() > 0.1
