"""benchmarks/bench_foot_lock.py's account of where a locked dance's foot sliding is left."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_foot_lock.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_foot_lock", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _dance(num_frames: int = 7) -> np.ndarray:
    joints = np.zeros((num_frames, 24, 3))
    joints[:, 7, 0] = 0.005 * np.arange(num_frames)  # the left ankle creeps 0.5 cm per frame
    return joints


def test_sliding_sources_splits_by_what_the_lock_did(bench):
    joints = _dance()
    weight = np.ones((7, 2))
    weight[:, 0] = [1.0, 1.0, 0.5, 0.5, 0.0, 0.0, 0.0]  # left: held, fading, untouched
    src = bench.sliding_sources(joints, joints, weight)
    # 6 frame steps x 4 foot joints, all slower than 1 cm per frame: 24 planted pairs; the left
    # ankle slides 0.5 cm on each of its 6, the other joints not at all.
    assert [src[k]["pairs"] for k in bench.SOURCES] == [16, 4, 4]
    assert src["held"]["cm"] == pytest.approx(1.0 / 16)
    assert src["fading"]["cm"] == pytest.approx(0.25)
    assert src["untouched"]["cm"] == pytest.approx(0.25)
    assert sum(src[k]["share"] for k in bench.SOURCES) == pytest.approx(1.0)
    for k in bench.SOURCES:
        assert src[k]["share_of_sliding"] == pytest.approx(1.0 / 3)
        assert src[k]["short_raw_runs"] == 0.0  # the raw feet are slow throughout
    pooled = bench.pool_sources([src, src])
    assert pooled["held"]["pairs"] == 32 and pooled["fading"]["cm"] == pytest.approx(0.25)
    assert "| fading | 16.7 % | 0.250 | 33 % | 0 % |" in bench.sources_table(pooled)


def test_sliding_sources_counts_raw_feet_that_creep_in_steps(bench):
    joints = _dance()
    raw = joints.copy()
    raw[3:, 8, 2] += 0.05  # the raw right ankle jumps 5 cm from frame 2 to 3: slow runs of 2 and 4
    src = bench.sliding_sources(raw, joints, np.ones((7, 2)))
    # Of the 24 held pairs, the right ankle's frames 0 and 1 are in a raw slow run of 2 frames.
    assert src["held"]["pairs"] == 24
    assert src["held"]["short_raw_runs"] == pytest.approx(2 / 24)
    assert src["fading"]["pairs"] == 0 and src["fading"]["cm"] == 0.0


def test_the_sources_add_up_to_the_foot_sliding_metric(bench):
    from justlmd.lmd_dataset.core.metrics import foot_sliding

    rng = np.random.default_rng(0)
    joints = np.cumsum(rng.normal(0.0, 0.006, (40, 24, 3)), axis=0)  # slow and fast frames
    weight = rng.choice([0.0, 0.4, 1.0], size=(40, 2))
    src = bench.sliding_sources(joints, joints, weight)
    pairs = sum(src[k]["pairs"] for k in bench.SOURCES)
    assert pairs > 0
    mean = sum(src[k]["pairs"] * src[k]["cm"] for k in bench.SOURCES) / pairs
    assert mean == pytest.approx(foot_sliding(joints))
