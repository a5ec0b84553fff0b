"""Music-feature recipes: ``beat41`` (beat/bar phase, smoothed onset, tempo) beside ``edge35``,
the downbeat estimate, and the recipe a saved model names."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_music import click_track

from justlmd.lmd_dataset.core.music import (
    BAR_PHASE,
    BEAT,
    BEAT_PHASE,
    MUSIC_RECIPES,
    ONSET_SMOOTH,
    TEMPO,
    estimate_beat_grid,
    load_audio,
    music_dim,
    music_features,
    music_features_at,
)


@pytest.fixture(scope="module")
def clicks_120():
    y, clicks = click_track(22050, 12.0, 120.0, first=0.5)
    return y, clicks, music_features(y, 22050), music_features(y, 22050, recipe="beat41")


def test_recipe_widths_and_unknown_recipe():
    assert MUSIC_RECIPES == {"edge35": 35, "beat41": 41}
    assert music_dim("beat41") == 41 and TEMPO.stop == 41
    with pytest.raises(ValueError, match="unknown music recipe 'jukebox'.*edge35, beat41"):
        music_features(np.zeros(22050, np.float32), 22050, recipe="jukebox")


def test_beat41_extends_edge35(clicks_120):
    """edge35's columns are kept exactly but for BEAT, which beat41 takes from its own tracker."""
    _, clicks, f35, f41 = clicks_120
    assert f41.shape == (f35.shape[0], 41) and f41.dtype == np.float32
    np.testing.assert_array_equal(f41[:, : BEAT.start], f35[:, : BEAT.start])
    assert np.isfinite(f41).all()
    beats = np.flatnonzero(f41[:, BEAT.start] > 0.5) / 30.0
    # Each click has a tracked beat within a frame (the envelope's latency is ~15 ms).
    d = np.array([np.min(np.abs(beats - c)) for c in clicks[1:-1]])
    assert np.all(d <= 1.0 / 30 + 1e-9), d


def test_beat_phase_is_zero_on_tracked_beats_and_continuous(clicks_120):
    _, _, _, f41 = clicks_120
    beats = np.flatnonzero(f41[:, BEAT.start] > 0.5)
    assert len(beats) >= 18
    # BEAT marks the nearest frame of a fractional beat time: within half a frame of phase 0.
    s, c = f41[beats, BEAT_PHASE.start], f41[beats, BEAT_PHASE.start + 1]
    assert np.all(np.abs(s) <= np.sin(2 * np.pi * 0.5 / 15) + 1e-4)
    assert np.all(c > 0.97)
    # Half-way between two beats the phase is pi: cos = -1.
    mid = (beats[:-1] + beats[1:]) // 2
    assert np.all(f41[mid, BEAT_PHASE.start + 1] < -0.95)
    # Unit circle everywhere, small steps (no jumps) frame to frame.
    r = np.hypot(f41[:, BEAT_PHASE.start], f41[:, BEAT_PHASE.start + 1])
    np.testing.assert_allclose(r, 1.0, atol=1e-5)
    assert np.max(np.abs(np.diff(f41[:, BEAT_PHASE], axis=0))) < 2 * np.pi / 15 + 1e-3


def test_bar_phase_turns_once_per_four_beats_and_tempo_column(clicks_120):
    _, _, _, f41 = clicks_120
    beats = np.flatnonzero(f41[:, BEAT.start] > 0.5)
    ang = np.unwrap(np.arctan2(f41[:, BAR_PHASE.start], f41[:, BAR_PHASE.start + 1]))
    turns = (ang[beats[-1]] - ang[beats[0]]) / (2 * np.pi)
    assert turns == pytest.approx((len(beats) - 1) / 4.0, abs=1e-3)
    np.testing.assert_allclose(f41[:, TEMPO.start], 0.0, atol=0.03)  # log2(120 / 120)
    assert f41[:, ONSET_SMOOTH.start].min() >= 0.0


def test_padding_continues_the_phase(clicks_120):
    y, _, _, f41 = clicks_120
    n = f41.shape[0]
    longer = music_features(y, 22050, num_frames=n + 30, recipe="beat41")
    np.testing.assert_array_equal(longer[:n], f41)
    ang = np.unwrap(np.arctan2(longer[:, BEAT_PHASE.start], longer[:, BEAT_PHASE.start + 1]))
    step = np.diff(ang[n - 5 :])
    np.testing.assert_allclose(step, step[0], atol=1e-4)  # keeps advancing at the last tempo
    assert step[0] == pytest.approx(2 * np.pi / 15, rel=0.05)  # 120 BPM = 15 frames per beat


def test_music_features_at_passes_the_recipe(clicks_120):
    y, _, _, f41 = clicks_120
    part = music_features_at(y, 22050, 2.0, 90, recipe="beat41")
    np.testing.assert_allclose(part, f41[60:150], atol=1e-4)


def test_silence_has_zero_phase_columns():
    f = music_features(np.zeros(22050 * 3, np.float32), 22050, recipe="beat41")
    assert np.isfinite(f).all()
    np.testing.assert_array_equal(f[:, BEAT_PHASE.start : TEMPO.stop][:, [0, 1, 2, 3, 5]], 0.0)


def test_downbeat_estimate_on_midi_songs(tmp_path):
    """LMD-Synth's MIDI songs change chord on every bar line: the estimate must find the bar."""
    from justlmd.lmd_dataset.synth import music as sm

    found = []
    for seed, tempo in ((1, 96.0), (2, 124.0)):
        plan = sm.plan_song(np.random.default_rng(seed), 40.0, tempo=tempo)
        path = tmp_path / f"s{seed}.wav"
        sm.render_song(plan, path)
        y, sr = load_audio(path)
        g = estimate_beat_grid(y, sr)
        assert g.tempo == pytest.approx(tempo, rel=0.05)
        est = g.downbeat_times() - 1.0 / 30  # the tracker's one-frame onset latency
        d = np.min(np.abs(est[:, None] - plan.downbeat_times()[None]), axis=1)
        found.append(float(np.mean(d < 0.07)))
    assert min(found) > 0.8, found


def test_saved_model_names_recipe_and_old_configs_load_as_edge35(tmp_path):
    from justlmd.models.denoiser import LMDDenoiser

    m = LMDDenoiser.from_preset("tiny", music_dim=41, music_recipe="beat41", lyrics_dim=16).eval()
    m.save_pretrained(tmp_path / "new")
    cfg = json.loads((tmp_path / "new" / "config.json").read_text())
    assert cfg["music_recipe"] == "beat41" and cfg["music_dim"] == 41
    with pytest.raises(ValueError, match="music_dim \\(35\\) does not match music_recipe 'beat41'"):
        LMDDenoiser.from_preset("tiny", music_recipe="beat41")

    old = LMDDenoiser.from_preset("tiny", lyrics_dim=16).eval()
    old.save_pretrained(tmp_path / "old")
    cfg = json.loads((tmp_path / "old" / "config.json").read_text())
    cfg.pop("music_recipe")  # what a folder saved before recipes existed holds
    (tmp_path / "old" / "config.json").write_text(json.dumps(cfg))
    back = LMDDenoiser.from_pretrained(tmp_path / "old").eval()
    assert back.config.music_recipe == "edge35"
    x = torch.randn(1, 30, 151, generator=torch.Generator().manual_seed(0))
    music = torch.randn(1, 30, 35, generator=torch.Generator().manual_seed(1))
    t = torch.tensor([10])
    with torch.no_grad():
        torch.testing.assert_close(back(x, t, music=music).sample, old(x, t, music=music).sample)
