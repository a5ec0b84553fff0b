"""Music features (EDGE baseline, 35-d at 30 fps) and audio loading."""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
import soundfile as sf

from justlmd.lmd_dataset.core.music import (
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


# ------------------------------------------------------------------------------------------------
# excerpts: music_features_at(..., context=seconds)


def click_track_tempo_change(
    sr: int = 22050, seconds: float = 120.0, change: float = 60.0, bpm: tuple[float, float] = (100.0, 128.0)
) -> tuple[np.ndarray, np.ndarray]:
    """1 kHz clicks (50 ms) at ``bpm[0]`` until ``change`` seconds, then at ``bpm[1]``, over a quiet
    chord; returns (samples, click times in seconds)."""
    t = np.arange(int(seconds * sr)) / sr
    y = sum(0.03 * np.sin(2 * np.pi * f * t) for f in (220.0, 277.2, 329.6))
    clicks = list(np.arange(0.25, change, 60.0 / bpm[0]))
    clicks += list(np.arange(clicks[-1] + 60.0 / bpm[1], seconds - 0.1, 60.0 / bpm[1]))
    n = int(0.05 * sr)
    click = 0.5 * np.exp(-np.arange(n) / sr * 80) * np.sin(2 * np.pi * 1000 * np.arange(n) / sr)
    for c in clicks:
        i = int(c * sr)
        y[i : i + n] += click[: len(y) - i]
    return y.astype(np.float32), np.asarray(clicks)


@pytest.fixture(scope="module")
def synth_song(tmp_path_factory):
    """A rendered 75 s LMD-Synth song (MIDI through fluidsynth), stereo (C, N), and its rate."""
    if shutil.which("fluidsynth") is None:
        pytest.skip("fluidsynth is not installed")
    from justlmd.lmd_dataset.synth import music as synth_music
    from justlmd.lmd_dataset.synth.generate import synthesize

    path = tmp_path_factory.mktemp("excerpt") / "song.wav"
    synth_music.render_song(synthesize(1, 75).plan, path)
    return load_audio(path, mono=False)


def test_excerpt_window_covering_the_whole_track_is_the_whole_track(clicks_120):
    from justlmd.lmd_dataset.core.music import music_features_at

    y = clicks_120[0]
    for recipe in ("edge35", "beat41"):
        whole = music_features_at(y, 22050, 1.0, 90, recipe=recipe)
        assert np.array_equal(music_features_at(y, 22050, 1.0, 90, recipe=recipe, context=10.0), whole)
    with pytest.raises(ValueError, match="context must be"):
        music_features_at(y, 22050, 1.0, 90, context=-1.0)


def _peak_agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the frames with an onset peak in either column that have one in both."""
    both, either = np.sum((a > 0.5) & (b > 0.5)), np.sum((a > 0.5) | (b > 0.5))
    return float(both / either) if either else 1.0


@pytest.mark.parametrize("recipe", ["edge35", "beat41"])
def test_excerpt_features_equal_the_whole_song_inside_the_span(synth_song, recipe):
    """A 20 s excerpt with the default ±10 s context against the same frames of the whole song.

    Tolerances (feature units): ONSET_ENV 0.02 and MFCC 0.25 (the log-mel floor, 80 dB under the
    loudest bin of the analysed audio, moves with it), CHROMA 1e-3, BEAT identical, ONSET_PEAK at
    least 60 % of the peaks shared (their threshold scales with the envelope's maximum over the
    analysed audio); beat41's phases and tempo 1e-6, its smoothed envelope 0.02. Measured on this
    song: ONSET_ENV <= 0.009, MFCC <= 0.14, CHROMA 0, 91-100 % of the onset peaks shared, beats,
    phases and tempo identical.
    """
    from justlmd.lmd_dataset.core.music import (
        BAR_PHASE,
        BEAT_PHASE,
        EXCERPT_CONTEXT_S,
        ONSET_SMOOTH,
        TEMPO,
        music_features_at,
    )

    y, sr = synth_song
    whole = music_features_at(y, sr, 0.0, num_music_frames(y.shape[-1], sr), recipe=recipe)
    for start in (20.0, 45.0):
        k, n = int(round(start * FPS)), 20 * FPS
        ref = whole[k : k + n]
        got = music_features_at(y, sr, start, n, recipe=recipe, context=EXCERPT_CONTEXT_S)
        d = np.abs(got - ref)
        assert d[:, ONSET_ENV].max() <= 0.02, (start, d[:, ONSET_ENV].max())
        assert d[:, MFCC].max() <= 0.25, (start, d[:, MFCC].max())
        assert d[:, CHROMA].max() <= 1e-3, (start, d[:, CHROMA].max())
        np.testing.assert_array_equal(got[:, BEAT], ref[:, BEAT])
        assert _peak_agreement(got[:, ONSET_PEAK], ref[:, ONSET_PEAK]) >= 0.6
        if recipe == "beat41":
            for cols in (BEAT_PHASE, BAR_PHASE, TEMPO):
                assert d[:, cols].max() <= 1e-6, (start, cols, d[:, cols].max())
            assert d[:, ONSET_SMOOTH].max() <= 0.02


@pytest.mark.parametrize("recipe", ["edge35", "beat41"])
def test_excerpt_beats_through_a_tempo_change(recipe):
    """100 BPM clicks for 60 s, then 128 BPM. The song-level tempo estimate is 128 BPM, so the whole
    song's beats follow the clicks only in the second half; an excerpt's tempo is its own.

    In the second half (an excerpt at 80-100 s with its ±10 s of context) the excerpt's beats are
    the whole song's, frame for frame. In the first half (20-40 s) they follow the 100 BPM clicks
    (within 2 frames: the envelope's onset latency) where the whole song's drift off them."""
    from justlmd.lmd_dataset.core.music import EXCERPT_CONTEXT_S, music_features_at

    sr = 22050
    y, clicks = click_track_tempo_change(sr)
    whole = music_features_at(y, sr, 0.0, num_music_frames(len(y), sr), recipe=recipe)
    n = 20 * FPS
    late = music_features_at(y, sr, 80.0, n, recipe=recipe, context=EXCERPT_CONTEXT_S)
    np.testing.assert_array_equal(late[:, BEAT], whole[80 * FPS : 80 * FPS + n, BEAT])
    early = music_features_at(y, sr, 20.0, n, recipe=recipe, context=EXCERPT_CONTEXT_S)
    beats = 20.0 + np.flatnonzero(early[:, BEAT.start]) / FPS
    in_span = clicks[(clicks >= 20.2) & (clicks < 39.8)]
    assert np.abs(beats[:, None] - clicks[None]).min(1).max() <= 2 / FPS
    assert np.abs(in_span[:, None] - beats[None]).min(1).max() <= 2 / FPS
    whole_beats = np.flatnonzero(whole[20 * FPS : 20 * FPS + n, BEAT.start]) / FPS + 20.0
    assert np.abs(whole_beats[:, None] - clicks[None]).min(1).max() > 4 / FPS


def test_load_audio_span_decodes_only_the_span(tmp_path):
    from justlmd.lmd_dataset.core.music import audio_duration, load_audio_span

    sr = 22050
    y = (0.3 * np.sin(2 * np.pi * 220 * np.arange(10 * sr) / sr)).astype(np.float32)
    stereo = np.stack([y, -0.5 * y], 1)
    for name, subtype in (("a.wav", "FLOAT"), ("a.flac", "PCM_24"), ("a.ogg", "VORBIS")):
        path = tmp_path / name
        sf.write(path, stereo, sr, subtype=subtype)
        full, _ = load_audio(path)
        span, rate, offset, total = load_audio_span(path, 3.25, 5.5)
        a = int(np.floor(3.25 * sr))
        assert rate == sr and total == pytest.approx(10.0) and offset == a / sr
        assert audio_duration(path) == pytest.approx(10.0)
        np.testing.assert_array_equal(span, full[a : int(np.ceil(5.5 * sr))])
        stereo_span, *_ = load_audio_span(path, 0.0, 1.0, mono=False)
        assert stereo_span.shape == (2, sr)
    # clipped to the file; asking past its end is an error naming it
    span, _, offset, _ = load_audio_span(tmp_path / "a.wav", -2.0, 99.0)
    assert offset == 0.0 and span.shape == (10 * sr,)
    with pytest.raises(ValueError, match=r"a\.wav: no audio between"):
        load_audio_span(tmp_path / "a.wav", 12.0, 13.0)
    with pytest.raises(FileNotFoundError, match="nope.ogg"):
        load_audio_span(tmp_path / "nope.ogg", 0.0, 1.0)


def _features_shape(_):
    y = np.random.default_rng(0).normal(0.0, 0.1, 22050 * 3).astype(np.float32)
    return music_features(y, 22050).shape


def test_music_features_work_in_a_forked_worker_after_the_parent_used_them():
    """The CQT chroma runs on a worker thread; a fork child (dataset / LMD-Synth workers) must
    not wait on the parent's thread, which it does not have."""
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork start method on this platform")
    assert _features_shape(0) == (90, 35)  # the parent's worker thread now exists
    with mp.get_context("fork").Pool(1) as pool:
        assert pool.map_async(_features_shape, [0]).get(timeout=120) == [(90, 35)]
