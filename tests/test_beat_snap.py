"""Beat snapping (``lmd_dataset.core.beat_snap``): a dance whose rests fall between the beats is
re-timed so that they land on them, within the rate bound, keeping its length and its ends."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from justlmd.lmd_dataset.core.beat_snap import (
    MAX_RATE,
    beat_snap_curve,
    resample_frames,
    snap_features_to_beats,
)
from justlmd.lmd_dataset.core.metrics import motion_beat_frames, phase_locking
from justlmd.lmd_dataset.core.motion import encode_motion, features_to_joints


def _swing(rests: np.ndarray, frames: int) -> np.ndarray:
    """A dance (T, 151) whose arms and pelvis swing back and forth, at rest on the frames ``rests``."""
    t = np.arange(frames, dtype=np.float64)
    phase = np.interp(t, rests, np.arange(len(rests)), left=0.0, right=len(rests) - 1.0)
    swing = np.cos(np.pi * phase)  # velocity 0 at every integer phase: the rests
    poses = np.zeros((frames, 72))
    poses[:, 16 * 3 + 2] = 0.6 * swing  # left shoulder
    poses[:, 17 * 3 + 2] = -0.6 * swing  # right shoulder
    trans = np.zeros((frames, 3))
    trans[:, 1] = 0.95
    trans[:, 0] = 0.2 * swing
    return encode_motion(poses, trans)


def _rests(frames: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = np.cumsum(rng.uniform(11.0, 17.0, size=frames // 10))
    return r[r < frames - 6]


def test_curve_lands_rests_on_beats_within_the_rate_bound():
    frames, grid = 600, np.arange(4.0, 600.0, 15.0)
    rests = _rests(frames)
    curve = beat_snap_curve(rests, grid, frames)
    src = curve.source_frames
    assert src.shape == (frames,) and src[0] == 0.0 and src[-1] == frames - 1
    assert np.all(np.diff(src) >= 0)
    rate = np.diff(src)
    # the chain's slopes are within the bound; the smooth (PCHIP) curve between them overshoots a little
    assert rate.max() <= MAX_RATE * 1.15 and rate.min() >= 1 / MAX_RATE / 1.15
    assert len(curve.anchors) >= 0.7 * len(rests)
    # every anchor is a rest shown on a beat, and the curve passes through it
    assert set(curve.anchors[:, 0]) <= set(grid) and set(curve.anchors[:, 1]) <= set(rests)
    np.testing.assert_allclose(
        np.interp(curve.anchors[:, 0], np.arange(frames), src), curve.anchors[:, 1], atol=1e-9
    )


def test_snapped_dance_locks_to_the_grid():
    frames, grid = 600, np.arange(4.0, 600.0, 15.0)
    feats = torch.as_tensor(_swing(_rests(frames), frames))[None]
    before = phase_locking(motion_beat_frames(features_to_joints(feats[0].double()).numpy()), grid)
    out, anchors = snap_features_to_beats(feats, grid)
    after = phase_locking(motion_beat_frames(features_to_joints(out[0].double()).numpy()), grid)
    assert out.shape == feats.shape and out.dtype == feats.dtype
    assert len(anchors) == 1 and len(anchors[0]) > 10
    assert before < 0.5 and after > 0.75
    # the ends and the length stay; the poses are the same dance's, re-timed, not invented
    torch.testing.assert_close(out[0, 0], feats[0, 0])
    torch.testing.assert_close(out[0, -1], feats[0, -1])
    x, x0 = out[0, :, 4], feats[0, :, 4]
    assert float(x.min()) >= float(x0.min()) - 1e-6 and float(x.max()) <= float(x0.max()) + 1e-6


def test_no_beats_or_no_rests_leave_the_dance_unchanged():
    feats = torch.as_tensor(_swing(_rests(300), 300))[None]
    same, anchors = snap_features_to_beats(feats, np.array([]))
    assert torch.equal(same, feats) and len(anchors[0]) == 0
    still = feats[:, :1].repeat(1, 300, 1)  # one pose held: no rest to move
    same, anchors = snap_features_to_beats(still, np.arange(5.0, 300.0, 15.0))
    assert torch.equal(same, still) and len(anchors[0]) == 0
    curve = beat_snap_curve([], [10.0, 20.0], 50)
    np.testing.assert_array_equal(curve.source_frames, np.arange(50.0))


def test_resample_frames_interpolates_between_neighbours():
    f = torch.arange(10, dtype=torch.float32)[:, None].repeat(1, 3)
    out = resample_frames(f, np.array([0.0, 2.5, 9.0]))
    torch.testing.assert_close(out[:, 0], torch.tensor([0.0, 2.5, 9.0]))


@pytest.mark.parametrize(
    "args, match",
    [
        (([10.0], [10.0], 1), "num_frames"),
        (([np.nan], [10.0], 50), "finite"),
        (([10.0], [10.0], 50, 1.0), "max_rate"),
        (([10.0], [10.0], 50, float("inf")), "max_rate"),
    ],
)
def test_bad_arguments_name_what_was_expected(args, match):
    with pytest.raises(ValueError, match=match):
        beat_snap_curve(*args)


def test_features_must_be_batched_151d():
    with pytest.raises(ValueError, match=r"\(B, T, 151\)"):
        snap_features_to_beats(torch.zeros(30, 151), [5.0])
