"""LMD-Synth's dancer on its own (no audio rendering): every gesture keyword is performed and
detected on its own lines only, planted feet do not slide, jumps leave the floor, the motion
beats lock to a jittered (estimated-looking) beat grid, and loudness changes how big it moves.

Dances are choreographed straight from a ``SongPlan`` (MIDI-style constant tempo, and a copy
with a jittered, drifting beat grid plus a loudness curve, as the lead builds for recordings).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from justlmd.lmd_dataset.core import gestures
from justlmd.lmd_dataset.core.keywords import KEYWORDS
from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy
from justlmd.lmd_dataset.synth import music
from justlmd.lmd_dataset.synth.dance import BODY_GESTURES, HALF_TIME_BPM, choreograph, gesture_keys
from justlmd.lmd_dataset.synth.lyrics import SynthLine, filler_line, keyword_line

FPS = 30


def _plan(tempo: float, seed: int = 0, jitter: bool = False, seconds: float | None = None) -> music.SongPlan:
    """A plan with room for a line per keyword plus a filler line after each (one or two bars
    per line as ``write_lyrics`` does); tempos outside MIDI's 80-160 BPM get a uniform grid."""
    bars_per_line = 2 if 4 * 60.0 / tempo < 2.2 else 1
    need = (2 * len(KEYWORDS) + 8) * bars_per_line * 4 * 60.0 / tempo + 3.0
    rng = np.random.default_rng(seed)
    plan = music.plan_song(rng, seconds or need, tempo=float(np.clip(tempo, 80, 160)))
    k = np.arange(plan.num_beats + 1)
    grid = plan.lead_in + k * 60.0 / tempo
    energy = None
    if jitter:
        from scipy.ndimage import gaussian_filter1d

        r = np.random.default_rng(seed + 100)
        spb = 60.0 / tempo
        # Slow tempo drift (+-6 %) and +-10 ms beat-tracking noise.
        drift = np.cumsum(0.06 * spb * np.sin(2 * np.pi * k / 37.0 + r.uniform(0, 6)))
        grid = grid + 0.3 * drift + r.normal(0.0, 0.010, len(k))
        grid = np.maximum.accumulate(grid + 1e-4 * k)
        energy = np.clip(gaussian_filter1d(r.uniform(0, 1, len(k)), 4) * 2.5 - 0.75, 0.0, 1.0)
    if jitter or tempo != plan.tempo:
        plan = dataclasses.replace(plan, tempo=float(tempo), beat_grid=grid, energy=energy,
                                   source="recording" if jitter else "midi")  # fmt: skip
    return plan


def _lines(plan: music.SongPlan, rng: np.random.Generator) -> list[SynthLine]:
    """Each keyword once, in order, each followed by a filler line; from bar 1 on."""
    nb = 2 if plan.seconds_per_bar < 2.2 else 1
    out, bar = [], 1
    for kw in KEYWORDS:
        for g in (kw, None):
            if bar + nb > plan.num_bars:
                break
            text = keyword_line(g, rng) if g else filler_line(rng)
            out.append(SynthLine(text, round(plan.bar_time(bar), 3), round(plan.bar_time(bar + nb), 3), g,
                                 "verse", bar, nb))  # fmt: skip
            bar += nb
    return out


def _dance(tempo: float, seed: int = 0, jitter: bool = False) -> dict:
    from justlmd.lmd_dataset.core.motion import smpl_to_joints

    plan = _plan(tempo, seed, jitter)
    rng = np.random.default_rng(seed + 1)
    lines = _lines(plan, rng)
    res = choreograph(plan, lines, rng)
    joints = np.asarray(smpl_to_joints(res.poses, res.trans), dtype=np.float64)
    return {"plan": plan, "lines": lines, "res": res, "joints": joints}


CASES = [(80.0, False), (118.0, True), (150.0, False), (186.0, True)]


@pytest.fixture(scope="module")
def dances() -> list[dict]:
    out = [_dance(t, seed=i, jitter=j) for i, (t, j) in enumerate(CASES)]
    for d in out:
        assert len(d["lines"]) >= 2 * len(KEYWORDS)  # every keyword has its line
    return out


def _frames(line: SynthLine, t0: float) -> tuple[int, int]:
    return int(np.ceil((line.start - t0) * FPS - 1e-6)), int(np.ceil((line.end - t0) * FPS - 1e-6))


def test_every_keyword_detected_on_its_lines_only(dances: list[dict]) -> None:
    """On a keyword line exactly its gesture is present; on filler lines (the base dance) none."""
    for d in dances:
        res, j = d["res"], d["joints"]
        scores = gestures.gesture_scores(j, FPS)
        for ln in d["lines"]:
            lo, hi = _frames(ln, res.t0)
            pres = gestures.gesture_presence(j, lo, hi, FPS, scores)
            present = {k for k, v in pres.items() if v >= gestures.PRESENCE}
            want = set() if ln.gesture is None else {ln.gesture}
            assert present == want, (d["plan"].tempo, ln.text, ln.gesture, present)
        acc = lyric_gesture_accuracy(j, d["lines"], FPS, t0=res.t0)
        assert acc == 1.0


def test_gesture_keys_cover_the_vocabulary() -> None:
    for kw in KEYWORDS:
        keys = gesture_keys(kw, np.zeros(6))
        assert len(keys) >= 2
    assert set(BODY_GESTURES) <= set(KEYWORDS)
    with pytest.raises(ValueError, match="unknown gesture"):
        gesture_keys("moonwalk", np.zeros(6))


def test_planted_feet_do_not_slide(dances: list[dict]) -> None:
    from justlmd.lmd_dataset.core.metrics import foot_sliding

    for d in dances:
        planted, j = d["res"].planted, d["joints"]
        assert planted.mean() > 0.3 and planted.any(axis=1).mean() > 0.75
        for side, (ankle, toe) in enumerate(((7, 10), (8, 11))):
            both = planted[1:, side] & planted[:-1, side]
            for joint in (ankle, toe):
                step = np.linalg.norm(np.diff(j[:, joint][:, [0, 2]], axis=0), axis=-1)[both]
                assert step.max() < 1e-6  # metres per frame: exactly still
                assert np.abs(j[:, joint, 1][1:][both] - j[:, joint, 1][:-1][both]).max() < 1e-6
        assert foot_sliding(j) < 0.5  # cm per planted frame (speed-threshold contacts)
        assert j[:, :, 1].min() > 0.0  # nothing below the floor


def _floor_lift(j: np.ndarray) -> np.ndarray:
    """(T,) height of the lower foot (ankle or toe) above its standing height, metres."""
    ankles, toes = j[:, [7, 8], 1], j[:, [10, 11], 1]
    lift = np.minimum(ankles - np.percentile(ankles, 10), toes - np.percentile(toes, 10))
    return lift.min(axis=1)


def test_jumps_leave_the_floor_and_land_on_the_beat(dances: list[dict]) -> None:
    for d in dances:
        res, j, plan = d["res"], d["joints"], d["plan"]
        both_up = _floor_lift(j)
        for ln in d["lines"]:
            lo, hi = _frames(ln, res.t0)
            if ln.gesture == "jump":
                assert both_up[lo:hi].max() > 0.10  # both feet well off the floor
                airborne = both_up[lo:hi] > 0.02
                assert 0.15 < airborne.mean() < 0.9
                assert not (res.planted[lo:hi][airborne]).any()
                # Every jump is airborne between the steps' beats (every beat, or every other in
                # half time): the landing's knee bend on the beat is the motion beat.
                tick = 1 if plan.tempo <= HALF_TIME_BPM else 2
                t = res.t0 + (lo + np.nonzero(airborne)[0]) / FPS
                ph = (plan.beat_phase(t) % tick) / tick
                assert (np.abs(ph - 0.5) < 0.45).all()
            elif ln.gesture not in ("turn", "step"):
                assert both_up[lo:hi].max() < 0.05  # the base dance's hops stay small


def test_whole_body_gestures_move_the_body(dances: list[dict]) -> None:
    """turn: full spins (one per bar, or per 2 bars in half time) ending facing the camera; drop: the pelvis sinks by
    more than 20 cm; step: each foot's ankle rises above 20 cm; back: the chest leans back."""
    import torch

    from justlmd.lmd_dataset.core.rotations import axis_angle_to_matrix

    for d in dances:
        res, j = d["res"], d["joints"]
        go = axis_angle_to_matrix(torch.as_tensor(res.poses[:, :3])).numpy()
        fwd = go[:, :, 2]
        yaw = np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))
        standing = np.median(j[:, 0, 1])
        for ln in d["lines"]:
            lo, hi = _frames(ln, res.t0)
            if ln.gesture == "turn":
                # A quarter turn per step: a step per beat, or every other beat in half time.
                tick = 1 if d["plan"].tempo <= HALF_TIME_BPM else 2
                turned = abs(yaw[min(hi, len(yaw) - 1)] - yaw[max(lo - 1, 0)])
                assert abs(turned - 2 * np.pi * ln.num_bars / tick) < 0.3, turned
            elif ln.gesture == "drop":
                assert standing - j[lo:hi, 0, 1].min() > 0.2
            elif ln.gesture == "step":
                for ankle in (7, 8):
                    assert j[lo:hi, ankle, 1].max() - j[:, ankle, 1].min() > 0.2
            elif ln.gesture == "back":
                f = gestures.body_frame_features(j)
                assert np.median(f["lean"][lo:hi]) < -0.08


def _beat_lock(joints: np.ndarray, plan: music.SongPlan, t0: float) -> float:
    """``metrics.beat_lock`` (PLV of the σ = 5 motion beats) in the plan's beat grid."""
    from justlmd.lmd_dataset.core.metrics import beat_lock

    grid = (plan.beat_time_array(np.arange(plan.num_beats + 1)) - t0) * FPS
    return beat_lock(joints, grid)


def test_motion_beats_lock_to_a_jittered_grid() -> None:
    """The base dance (filler lyrics) on jittered, drifting grids locks to its own beats and not
    to another song's grid of a similar tempo."""
    locks, others = [], []
    for seed, tempo in ((3, 96.0), (4, 112.0), (5, 140.0)):
        plan = _plan(tempo, seed, jitter=True, seconds=60.0)
        other = _plan(tempo * 1.07, seed + 10, jitter=True, seconds=80.0)
        rng = np.random.default_rng(seed)
        lines = [SynthLine(filler_line(rng), round(plan.bar_time(1), 3), round(plan.bar_time(2), 3), None,
                           "verse", 1, 1)]  # fmt: skip
        res = choreograph(plan, lines, rng)
        from justlmd.lmd_dataset.core.motion import smpl_to_joints

        j = np.asarray(smpl_to_joints(res.poses, res.trans), dtype=np.float64)
        locks.append(_beat_lock(j, plan, res.t0))
        others.append(_beat_lock(j, other, res.t0))
    assert min(locks) >= 0.7, locks
    assert np.mean(locks) >= 4 * np.mean(others), (locks, others)


def test_half_time_above_the_threshold() -> None:
    assert 120.0 < HALF_TIME_BPM < 135.0


def test_energy_changes_amplitude() -> None:
    """The same dance on a quiet and on a loud recording: louder = bigger, faster moves."""
    from justlmd.lmd_dataset.core.motion import smpl_to_joints

    base = _plan(104.0, 2, jitter=True, seconds=40.0)
    speeds, dips = [], []
    for level in (0.15, 1.0):
        plan = dataclasses.replace(base, energy=np.full(base.num_beats + 1, level))
        rng = np.random.default_rng(9)
        lines = [
            SynthLine("we glow", round(plan.bar_time(1), 3), round(plan.bar_time(2), 3), None, "verse", 1, 1)
        ]
        res = choreograph(plan, lines, rng)
        j = np.asarray(smpl_to_joints(res.poses, res.trans), dtype=np.float64)
        speeds.append(np.linalg.norm(np.diff(j, axis=0), axis=-1).mean())
        dips.append(np.percentile(j[:, 0, 1], 95) - np.percentile(j[:, 0, 1], 5))
    assert speeds[1] > 1.25 * speeds[0], speeds
    assert dips[1] > 1.25 * dips[0], dips
