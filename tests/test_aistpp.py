"""AIST++ reader (glitch repair / cut, floor, beat phase) and LMD-Synth 3's real-dance choreographer.

The behaviour is checked on small AIST++-format files made here (a dancer who turns steadily and
pauses on every beat), so nothing needs ../shared; one test reads the real files when they exist.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset import aistpp
from justlmd.lmd_dataset.core.kinematics import smpl_to_joints

SHARED = Path(__file__).resolve().parents[2] / "shared" / "aistpp"


def beat_dance(seconds: float, bpm: float, phase: float = 0.0, floor: float = 0.95, seed: int = 0):
    """(poses, trans) at 30 fps: the body turns about y at a speed ``~ sin^2(pi (t - phase) / P)``,
    so every joint's speed has its minimum exactly on the beats ``phase + k P``; arms sway a little.
    The floor is at y = ``floor`` (as in AIST++'s files)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 30)
    t = np.arange(n) / 30.0
    period = 60.0 / bpm
    u = t - phase
    yaw = 1.2 * (u - period / (2 * math.pi) * np.sin(2 * math.pi * u / period))
    poses = np.zeros((n, 72))
    poses[:, 1] = yaw
    arm = 0.3 * (1 - np.cos(2 * math.pi * u / period))  # also still on the beat
    poses[:, 16 * 3 + 2] = -1.2 + arm
    poses[:, 17 * 3 + 2] = 1.2 - arm
    poses[:, 3:] += rng.normal(0, 0.002, (n, 69))
    trans = np.zeros((n, 3))
    trans[:, 1] = floor + 0.93
    return poses, trans


def write_seq(folder: Path, name: str, poses, trans, bpm: float, genre="LO", dancer="d13", situation="FM"):
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / f"{name}.npz", poses=poses.astype(np.float32), trans=trans.astype(np.float32),
             fps=np.int32(30), genre=np.array(genre), music=np.array(f"m{genre}0"), bpm=np.int32(bpm),
             dancer=np.array(dancer), situation=np.array(situation))  # fmt: skip
    return folder / f"{name}.npz"


def test_a_clean_sequence_is_levelled_to_the_floor_and_its_beat_phase_is_found(tmp_path):
    poses, trans = beat_dance(20.0, 100.0, phase=0.21)
    f = write_seq(tmp_path / "motions", "gLO_sFM_cAll_d13_mLO0_ch01", poses, trans, 100)
    report = aistpp.GlitchReport()
    (piece,) = aistpp.load_sequence(f, report=report)
    j = piece.motion.joints()
    feet = j[:, [7, 8, 10, 11], 1].min(axis=1)
    assert abs(float(np.median(feet))) < 0.05  # ground at y = 0, not at 0.95 m
    assert piece.bpm == 100 and piece.genre == "LO" and piece.dancer == "d13"
    period = 0.6
    err = abs(piece.beat_phase - 0.21) % period
    assert min(err, period - err) < 2.5 / 30  # within 2.5 frames
    assert piece.beat_plv > 0.9
    assert report.glitch_events == 0 and report.repaired_frames == 0


def test_short_glitches_are_interpolated_and_long_ones_cut(tmp_path):
    poses, trans = beat_dance(30.0, 100.0)
    trans[60:62, 0] += 2.0  # the whole body jumps 2 m for two frames, and back
    poses[300:303, 1] += math.pi * 0.99  # the root flips 178 deg for three frames
    poses[500:560, 1] += math.pi * 0.99  # ... and for 2 s: too long to repair
    f = write_seq(tmp_path, "gLO_sFM_cAll_d13_mLO0_ch02", poses, trans, 100)
    report = aistpp.GlitchReport()
    pieces = aistpp.load_sequence(f, min_seconds=2.5, report=report)
    assert report.repaired_frames == 2 + 3
    assert report.cut_events == 2
    # the 2 s flipped part is shorter than min_seconds and dropped; before and after remain
    assert [p.first_frame for p in pieces] == [0, 560]
    assert report.dropped_frames == 60
    for p in pieces:
        step, turn = aistpp.frame_steps(p.motion.poses.astype(np.float64), p.motion.trans.astype(np.float64))
        assert step.max() <= aistpp.MAX_JOINT_STEP and turn.max() <= aistpp.MAX_ROOT_TURN_DEG
    fixed = pieces[0].motion.trans[58:64, 0]
    assert np.abs(np.diff(fixed)).max() < 0.05  # the jump is gone, not smoothed into a slide


def test_bad_files_are_named_with_the_field(tmp_path):
    poses, trans = beat_dance(5.0, 100.0)
    f = tmp_path / "x.npz"
    np.savez(f, poses=poses, trans=trans)
    with pytest.raises(aistpp.AistppFormatError, match=r"x\.npz.*missing the field.*bpm"):
        aistpp.read_npz(f)
    g = write_seq(tmp_path, "y", poses[:, :60], trans, 100)
    with pytest.raises(aistpp.AistppFormatError, match=r"y\.npz: 'poses' must be \(T, 72\)"):
        aistpp.read_npz(g)
    with pytest.raises(FileNotFoundError, match="AIST\\+\\+ folder not found"):
        aistpp.load_aistpp(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no AIST\\+\\+ .npz motion files"):
        aistpp.load_aistpp(tmp_path / "empty")


def test_dancers_can_be_held_out(tmp_path):
    for d in ("d13", "d14"):
        p, t = beat_dance(6.0, 110.0)
        write_seq(tmp_path / "motions", f"gLO_sBM_cAll_{d}_mLO1_ch01", p, t, 110, dancer=d)
    pieces, report = aistpp.load_aistpp(tmp_path, exclude_dancers=["d14"])
    assert [p.dancer for p in pieces] == ["d13"] and report.sequences == 1


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/aistpp is not here")
def test_real_aistpp_files_read_as_canonical_pieces():
    files = aistpp.sequence_files(SHARED)[:3]
    for f in files:
        for p in aistpp.load_sequence(f):
            j = p.motion.joints()
            assert abs(float(np.median(j[:, [7, 8, 10, 11], 1].min(axis=1)))) < 0.06
            head_above_ankles = float(np.median(j[:, 15, 1] - j[:, [7, 8], 1].min(axis=1)))
            assert 1.2 < head_above_ankles < 1.5
            assert 80 <= p.bpm <= 135 and 0 <= p.beat_phase < 60.0 / p.bpm


# --------------------------------------------------------------------- LMD-Synth 3's dancer
def _library(tmp_path):
    from justlmd.lmd_dataset.synth.real_dance import DanceLibrary

    pieces = []
    for i, (bpm, genre) in enumerate([(100, "LO"), (100, "LO"), (120, "HO"), (120, "HO")]):
        p, t = beat_dance(40.0, bpm, phase=0.1 * i, seed=i)
        f = write_seq(
            tmp_path / "lib", f"g{genre}_sFM_cAll_d{10 + i}_m{genre}0_ch0{i}", p, t, bpm, genre=genre
        )
        pieces.extend(aistpp.load_sequence(f))
    return DanceLibrary(pieces)


def test_real_dancers_are_warped_onto_the_song_beats_with_gestures_and_no_pops(tmp_path):
    from justlmd.lmd_dataset.core.metrics import beat_lock, lyric_gesture_accuracy
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.lyrics import write_lyrics
    from justlmd.lmd_dataset.synth.real_dance import choreograph_real

    lib = _library(tmp_path)
    rng = np.random.default_rng(5)
    plan = music.plan_song(rng, 50.0, tempo=108.0)  # 8 % faster than the LO dances, 10 % slower than HO
    lines = write_lyrics(plan, rng, keyword_rate=0.5)
    res = choreograph_real(plan, lines, rng, lib)
    j = smpl_to_joints(res.poses, res.trans)
    assert j.shape[0] == int(round((plan.music_end - res.t0) * 30))
    genres = {m[1] for m in res.bar_moves if m is not None}
    assert len(genres) == 1  # one genre per song
    beats = (plan.beat_times() - res.t0) * 30.0
    beats = beats[(beats >= 0) & (beats < j.shape[0])]
    # Outside the keyword lines the warped dancers pause exactly on the song's beats.
    assert beat_lock(j, beats) > 0.5
    steps = np.linalg.norm(np.diff(j, axis=0), axis=-1)
    assert (
        steps.max() < 0.46
    )  # no pop: below real dancers' 99.9th percentile per frame (joins, gesture blends)
    truth = [{"text": ln.text, "start": ln.start, "end": ln.end, "gesture": ln.gesture} for ln in lines]
    assert sum(ln.gesture is not None for ln in lines) >= 3
    assert lyric_gesture_accuracy(j, truth, t0=res.t0) >= 0.8
    feet = j[:, [7, 8, 10, 11], 1].min(axis=1)
    assert float(np.percentile(feet, 10)) > -0.03  # on the floor, not in it


def test_no_fitting_dance_is_a_clear_error(tmp_path):
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.lyrics import write_lyrics
    from justlmd.lmd_dataset.synth.real_dance import DanceLibrary, choreograph_real

    p, t = beat_dance(20.0, 100.0)
    lib = DanceLibrary(aistpp.load_sequence(write_seq(tmp_path, "gLO_sFM_cAll_d13_mLO0_ch01", p, t, 100)))
    rng = np.random.default_rng(1)
    plan = music.plan_song(rng, 30.0, tempo=150.0)  # 1.5x: neither a 15 % stretch nor half time
    with pytest.raises(ValueError, match="no real dance fits a song at 150.0 BPM"):
        choreograph_real(plan, write_lyrics(plan, rng), rng, lib)


def test_prepare_exports_aistpp_as_a_dataset_folder_with_held_out_dancers_in_test(tmp_path):
    import argparse

    import datasets

    from justlmd.lmd_dataset import prepare

    raw = tmp_path / "aist" / "motions"
    for dancer in ("d13", aistpp.HELD_OUT_DANCERS[0]):
        p, t = beat_dance(6.0, 110.0)
        write_seq(raw, f"gLO_sBM_cAll_{dancer}_mLO1_ch01", p, t, 110, dancer=dancer, situation="BM")
    parser = argparse.ArgumentParser()
    prepare.add_arguments(parser)
    out = tmp_path / "aistpp"
    args = parser.parse_args(["--raw", str(raw.parent), "--config", "aistpp", "--out", str(out)])
    assert prepare.run(args) == 0
    ds = datasets.load_dataset(str(out))
    assert set(ds) == {"train", "test"}
    row = ds["test"][0]
    assert row["dancer"] == aistpp.HELD_OUT_DANCERS[0] and ds["train"][0]["dancer"] == "d13"
    assert row["has_audio"] is False and row["audio"] is None and row["lyrics"] == []
    assert np.asarray(row["motion"]).shape == (180, 151) and row["bpm"] == 110
    card = (out / "README.md").read_text()
    assert "license: cc-by-4.0" in card and "AI Choreographer" in card
    assert "- text-to-3d" in card and "music-to-dance" in card


def test_root_blend_rejoins_a_spinning_dancer_the_short_way():
    """A real dancer doing 4 turns during a keyword line: fading the gesture out must not unwind
    the 4 turns in the 13 frames of the fade (seen as a 178 deg turn in one frame)."""
    from justlmd.lmd_dataset.synth.real_dance import _blend_root, _yaw_quat

    n = 150
    spin = _yaw_quat(np.linspace(0, -8 * np.pi, n))  # 4 turns in 5 s
    still = _yaw_quat(np.full(n, 0.3))
    w = np.clip(np.minimum(np.arange(n) / 13.0, (n - 1 - np.arange(n)) / 13.0), 0, 1)
    q = _blend_root(spin, still, w)
    dots = np.abs((q[1:] * q[:-1]).sum(-1)).clip(max=1.0)
    per_frame = np.degrees(2 * np.arccos(dots))
    assert per_frame.max() < 35.0  # the spin itself is 9.6 deg a frame; the fades add a little
    np.testing.assert_allclose(np.abs((q[-1] * spin[-1]).sum()), 1.0, atol=1e-9)  # back on the dancer
