"""LMD-Synth: determinism, layout, beats vs librosa, gestures vs shuffled lyrics, feet, joint
limits and motion beats. Two songs of 30 s (plus a regeneration for determinism)."""

from __future__ import annotations

import filecmp
import json
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset.core import gestures
from justlmd.lmd_dataset.core.keywords import KEYWORD_FORMS, KEYWORDS, keyword_of
from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy
from justlmd.lmd_dataset.synth.generate import TEST_DIR, TRAIN_DIR, generate_dataset, plan_dataset, synthesize
from justlmd.lmd_dataset.synth.lyrics import filler_line, keyword_line

SEED = 7
HOURS = 60.0 / 3600.0  # two songs of 30 s
FILES = ("audio.wav", "lyrics.lrc", "sliced.json", "synth.json")


def _dataset(root: Path, workers: int) -> dict:
    return generate_dataset(
        root,
        hours=HOURS,
        seed=SEED,
        workers=workers,
        min_seconds=30,
        max_seconds=30,
        test_fraction=0.5,
        progress=False,
    )


@pytest.fixture(scope="module")
def synth_set(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("lmdsynth") / "set"
    _dataset(root, workers=1)
    return root


def _songs(root: Path) -> list[Path]:
    return sorted(root.glob("Songs_*/*/synth.json"))


def _smpl_path(song: Path) -> Path:
    p = song / "smplfull.json"
    return p if p.is_file() else song / "output-smpl-3d" / "smplfull.json"


@pytest.fixture(scope="module")
def songs(synth_set: Path) -> list[dict]:
    """Per song: its folder, synth.json, the motion read back from smplfull.json and its joints."""
    from justlmd.lmd_dataset.core.easymocap import load_smplfull
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion

    out = []
    for sj in _songs(synth_set):
        truth = json.loads(sj.read_text())
        motion = smplfit_to_motion(load_smplfull(_smpl_path(sj.parent)))
        out.append(
            {"dir": sj.parent, "truth": truth, "motion": motion, "joints": motion.joints().astype(np.float64)}
        )
    assert len(out) == 2
    return out


def test_layout_and_keys(synth_set: Path, songs: list[dict]) -> None:
    import soundfile as sf

    from justlmd.lmd_dataset.core.lyrics import parse_lrc, sliced_groups

    assert (synth_set / "README.md").is_file() and "synthetic" in (
        synth_set / "README.md"
    ).read_text().lower()
    assert (
        len(list((synth_set / TRAIN_DIR).iterdir())) == 1 and len(list((synth_set / TEST_DIR).iterdir())) == 1
    )
    for s in songs:
        d, t = s["dir"], s["truth"]
        for name in FILES:
            assert (d / name).is_file(), name
        assert _smpl_path(d).is_file()
        if d.parent.name == TEST_DIR:
            assert (d / "output-smpl-3d" / "smplfull.json").is_file()  # the release's test layout
        for key in ("tempo", "beats", "downbeats", "sections", "lines", "synthetic", "seed"):
            assert key in t, key
        assert t["synthetic"] is True and 80 <= t["tempo"] <= 160
        beats = np.asarray(t["beats"])
        assert np.allclose(np.diff(beats), 60.0 / t["tempo"], atol=1e-5)
        assert np.allclose(t["downbeats"], beats[::4], atol=1e-6)
        names = [sec["name"] for sec in t["sections"]]
        assert names[0] == "intro" and names[-1] == "outro" and {"verse", "chorus"} <= set(names)
        info = sf.info(str(d / "audio.wav"))
        assert (info.samplerate, info.channels, info.subtype) == (18000, 2, "PCM_16")
        assert abs(info.duration - t["duration"]) < 1e-3
        # Lyrics: on the bar grid, the LRC carries the same lines, motion starts at the first stamp.
        lines = t["lines"]
        bar = 4 * 60.0 / t["tempo"]
        for ln in lines:
            k = (ln["start"] - t["lead_in"]) / bar
            assert abs(k - round(k)) < 1e-3 and ln["end"] > ln["start"]
            assert ln["gesture"] == keyword_of(ln["text"])
        parsed = [ln for ln in parse_lrc((d / "lyrics.lrc").read_text(), duration=info.duration) if ln.text]
        assert [(p.text, round(p.start, 3), round(p.end, 3)) for p in parsed] == [
            (ln["text"], ln["start"], ln["end"]) for ln in lines
        ]
        assert t["t0"] == lines[0]["start"] > 0.0  # a lead-in before the first lyric
        all_lrc = parse_lrc((d / "lyrics.lrc").read_text())
        assert json.loads((d / "sliced.json").read_text()) == sliced_groups(all_lrc)
        assert (
            s["motion"].num_frames == t["num_frames"] == round((beats[-1] + 60.0 / t["tempo"] - t["t0"]) * 30)
        )
        # Read back through the EasyMocap path: levelled (camera tilt undone) and grounded.
        feet = s["joints"][:, [7, 8, 10, 11], 1]
        assert abs(np.percentile(feet.min(axis=1), 10)) < 0.01 and feet.min() > -0.01
        assert 1.0 <= t["camera"]["tilt_deg"] <= 5.0


def test_readback_matches_generator(songs: list[dict]) -> None:
    """smplfull.json round trip (camera space, tilted) gives back the generated canonical motion."""
    s = songs[0]
    song = synthesize(s["truth"]["seed"], s["truth"]["requested_seconds"])
    assert np.abs(song.motion.joints() - s["joints"]).max() < 2e-4


def test_deterministic_and_parallel(tmp_path: Path, synth_set: Path) -> None:
    """Same seed -> byte-identical files, with 2 worker processes as with 1."""
    other = tmp_path / "again"
    _dataset(other, workers=2)
    a = sorted(p.relative_to(synth_set) for p in synth_set.rglob("*") if p.is_file())
    b = sorted(p.relative_to(other) for p in other.rglob("*") if p.is_file())
    assert a == b and len(a) >= 12
    for rel in a:
        assert filecmp.cmp(synth_set / rel, other / rel, shallow=False), rel
    # Different seed, different songs.
    plan_a, plan_b = plan_dataset(HOURS, SEED, 30, 30, 0.5), plan_dataset(HOURS, SEED + 1, 30, 30, 0.5)
    assert [p[3] for p in plan_a] != [p[3] for p in plan_b]


def test_beats_match_librosa(songs: list[dict]) -> None:
    """The known beats are what librosa's tracker (the project's beat_frames, 30 fps) hears.

    librosa's beats lag the MIDI note-ons by a constant ~1.5 frames (its onset envelope plus the
    soundfont's attacks), so the lag is measured (and bounded) and removed before matching.
    Octave errors (the tracker at half or double tempo) are allowed: then every other beat, or
    the half-beats, form the reference grid.
    """
    import soundfile as sf

    from justlmd.lmd_dataset.core.music import beat_frames

    for s in songs:
        t = s["truth"]
        audio, sr = sf.read(str(s["dir"] / "audio.wav"), dtype="float32")
        det = beat_frames(audio, sr).astype(np.float64)
        det = det[det > 2 * 30]  # skip the tracker's start-up
        spb = 60.0 / t["tempo"] * 30
        grid = np.asarray(t["beats"]) * 30
        ratio = np.median(np.diff(det)) / spb
        if ratio < 0.75:  # double tempo: half-beats count
            grid = np.sort(np.concatenate([grid, grid + spb / 2]))
        assert 0.4 < ratio < 2.2
        diff = det[:, None] - grid[None, :]
        nearest = diff[np.arange(len(det)), np.abs(diff).argmin(axis=1)]
        lag = float(np.median(nearest))
        assert -0.5 <= lag <= 2.5, lag
        within = np.abs(nearest - lag) <= 2.0
        assert within.mean() >= 0.85, within.mean()


def test_gestures_own_output_vs_shuffled(songs: list[dict]) -> None:
    accs, n_lines = [], 0
    for s in songs:
        t = s["truth"]
        acc = lyric_gesture_accuracy(s["joints"], t["lines"], t0=t["t0"])
        assert acc is not None
        n = sum(ln["gesture"] is not None for ln in t["lines"])
        accs.append(acc * n)
        n_lines += n
    assert n_lines >= 8
    assert sum(accs) / n_lines >= 0.95
    # Shuffled: the same motion with the gestures of the keyword lines permuted (chance is about
    # 1/len(KEYWORDS) plus the lines a permutation leaves alone) and with the other song's lines
    # laid over it.
    rng = np.random.default_rng(0)
    shuffled = []
    for s in songs:
        t = s["truth"]
        kw = [i for i, ln in enumerate(t["lines"]) if ln["gesture"]]
        for _ in range(20):
            perm = rng.permutation(len(kw))
            lines = [dict(ln) for ln in t["lines"]]
            for i, j in zip(kw, perm):
                lines[i]["gesture"] = t["lines"][kw[j]]["gesture"]
            shuffled.append(lyric_gesture_accuracy(s["joints"], lines, t0=t["t0"]))
    a, b = songs
    for x, y in ((a, b), (b, a)):
        cross = lyric_gesture_accuracy(x["joints"], y["truth"]["lines"], t0=y["truth"]["t0"])
        if cross is not None:
            shuffled.append(cross)
    assert np.mean(shuffled) < 0.35, np.mean(shuffled)
    # The per-keyword counts add up to the accuracy, and a line's keyword counts under its own name.
    from justlmd.lmd_dataset.core.metrics import lyric_gesture_hits

    t = songs[0]["truth"]
    hits = lyric_gesture_hits(songs[0]["joints"], t["lines"], t0=t["t0"])
    assert set(hits) == {ln["gesture"] for ln in t["lines"] if ln["gesture"]}
    assert sum(h for h, _ in hits.values()) / sum(n for _, n in hits.values()) == pytest.approx(
        lyric_gesture_accuracy(songs[0]["joints"], t["lines"], t0=t["t0"])
    )
    one = next(iter(hits))
    assert lyric_gesture_hits(songs[0]["joints"], t["lines"], t0=t["t0"], keywords=[one]) == {one: hits[one]}


def test_feet_planted_do_not_slide(songs: list[dict]) -> None:
    from justlmd.lmd_dataset.core.metrics import foot_sliding

    for s in songs:
        song = synthesize(s["truth"]["seed"], s["truth"]["requested_seconds"])
        planted = song.dance.planted  # (T, 2) by construction
        assert planted.mean() > 0.3
        j = s["joints"]
        for side, (ankle, toe) in enumerate(((7, 10), (8, 11))):
            both = planted[1:, side] & planted[:-1, side]
            for joint in (ankle, toe):
                step = np.linalg.norm(np.diff(j[:, joint][:, [0, 2]], axis=0), axis=-1)[both]
                assert step.max() < 1e-3  # metres per frame
        assert foot_sliding(j) < 0.3  # cm per planted frame (speed-threshold contacts)
        # Some foot is on the floor at every frame but during short jumps.
        assert (planted.any(axis=1)).mean() > 0.85


def test_joint_limits(songs: list[dict]) -> None:
    for s in songs:
        poses = s["motion"].poses.reshape(-1, 24, 3).astype(np.float64)
        knee = poses[:, [4, 5]]
        ang = np.degrees(np.linalg.norm(knee, axis=-1))
        assert ang.max() < 130.0
        # Knees only flex (a positive rotation about their x axis), never hyperextend or twist.
        assert (knee[..., 0] > -1e-3).all() and np.abs(knee[..., 1:]).max() < 1e-3
        elbow = np.degrees(np.linalg.norm(poses[:, [18, 19]], axis=-1))
        assert elbow.max() < 150.0
        hip = np.degrees(np.linalg.norm(poses[:, [1, 2]], axis=-1))
        assert hip.max() < 120.0  # high knees ("step") flex the hip up to ~115 deg
        joints = s["joints"]
        assert (joints[:, :, 1] > -0.02).all()  # nothing below the floor
        bone = np.linalg.norm(joints[:, 15] - joints[:, 12], axis=-1)
        assert np.ptp(bone) < 1e-4  # rigid skeleton


def test_motion_beats_on_music_beats(songs: list[dict]) -> None:
    """Joint-speed minima sit on the beats: most motion beats (σ = 5 smoothed speed minima, the
    metrics' definition) are within 3 frames of an accent beat (every beat, or every other beat
    in half time above ``HALF_TIME_BPM``), most accent beats have one, the BAS of the metrics
    module is high, and the beat lock (PLV of the motion beats' phases in the beat grid) is high
    against the song's own beats and low against the other song's."""
    from justlmd.lmd_dataset.core.metrics import beat_align_score, beat_lock, motion_beat_frames
    from justlmd.lmd_dataset.synth.dance import HALF_TIME_BPM

    grids = [(np.asarray(s["truth"]["beats"]) - s["truth"]["t0"]) * 30 for s in songs]
    for i, s in enumerate(songs):
        t, j = s["truth"], s["joints"]
        mb = motion_beat_frames(j).astype(np.float64)
        beats = grids[i]
        every = 1 if t["tempo"] <= HALF_TIME_BPM else 2
        accent = beats[np.arange(len(beats)) % every == 0]
        accent = accent[(accent > 10) & (accent < len(j) - 10)]
        on_beat = np.abs(mb[:, None] - accent[None, :]).min(axis=1) <= 3
        assert on_beat.mean() >= 0.75, on_beat.mean()
        found = np.abs(accent[:, None] - mb[None, :]).min(axis=1) <= 3
        assert found.mean() >= 0.6, found.mean()
        inside = beats[(beats > 3) & (beats < len(j) - 3)]
        assert beat_align_score(j, inside, direction="motion") > 0.7
        # Shifted by half a beat, the same motion aligns far worse.
        half = 30 * 30.0 / t["tempo"]
        assert beat_align_score(j, inside + half, direction="motion") < beat_align_score(
            j, inside, direction="motion"
        )
        own, other = beat_lock(j, beats), beat_lock(j, grids[1 - i])
        assert own >= 0.6 and own >= 2.5 * other, (own, other)


def test_keywords_and_vocabulary() -> None:
    from justlmd.lmd_dataset.core.keywords import GESTURE_DESCRIPTIONS
    from justlmd.lmd_dataset.synth.lyrics import KEYWORD_TEMPLATES

    assert len(KEYWORDS) >= 16 and len(set(KEYWORDS)) == len(KEYWORDS)
    assert KEYWORDS[:8] == ("up", "down", "clap", "wave", "point", "no", "fly", "left")  # class ids kept
    assert set(GESTURE_DESCRIPTIONS) == set(KEYWORD_TEMPLATES) == set(KEYWORDS)
    assert set(KEYWORD_FORMS.values()) == set(KEYWORDS)
    assert keyword_of("Put your hands UP!") == "up"
    assert keyword_of("everybody clapping now") == "clap"
    assert keyword_of("we dance tonight") is None
    assert keyword_of("uptown") is None  # whole words only
    # Synonyms map to one gesture class.
    for text, kw in (("spin me round", "turn"), ("turn around", "turn"), ("spinning", "turn"),
                     ("hit the floor", "drop"), ("run to you", "step"), ("walk with me", "step"),
                     ("I love you", "heart"), ("my heart", "heart"), ("so high", "up"),
                     ("jumping", "jump"), ("shake it", "shake"), ("don't stop", "stop"),
                     ("come back", "back"), ("to the right", "right")):  # fmt: skip
        assert keyword_of(text) == kw, text
    rng = np.random.default_rng(1)
    for _ in range(300):
        assert keyword_of(filler_line(rng)) is None
    for kw in KEYWORDS:
        for _ in range(20):
            line = keyword_line(kw, rng)
            assert keyword_of(line) == kw
            assert {KEYWORD_FORMS[w] for w in line.lower().split() if w in KEYWORD_FORMS} == {kw}


def test_detectors_on_bad_input_and_no_keywords() -> None:
    with pytest.raises(ValueError, match="T, 24, 3"):
        gestures.gesture_scores(np.zeros((10, 23, 3)))
    bad = np.zeros((5, 24, 3))
    bad[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match="frame 3"):
        gestures.detect_gesture(bad, 0, 5)
    from justlmd.lmd_dataset.core.skeleton import rest_joint_positions

    still = np.repeat(rest_joint_positions()[None], 60, axis=0)
    assert lyric_gesture_accuracy(still, [{"text": "we dance", "start": 0.0, "end": 2.0}]) is None
    with pytest.raises(ValueError, match="unknown gesture"):
        lyric_gesture_accuracy(still, [], keywords=["moonwalk"])


def test_cli_rejects_bad_arguments(tmp_path: Path, capsys) -> None:
    from justlmd.cli import main

    assert main(["synth", "--out", str(tmp_path / "x"), "--hours", "-1"]) == 2
    assert "hours" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "x"), "--min-seconds", "90", "--max-seconds", "40"]) == 2


def test_loads_through_the_builder(synth_set: Path, songs: list[dict], tmp_path: Path) -> None:
    """A fresh set loads through the JustLMD builder like a release folder, synthetic-flagged,
    with the motion, the motion offset (first LRC stamp) and the lyrics of the ground truth."""
    builder = pytest.importorskip("justlmd.lmd_dataset.hub.builder")
    ds = builder.build_dataset(synth_set, config_name="songs", cache_dir=tmp_path / "cache")
    rows = {r["id"]: r for split in ds.values() for r in split}
    assert set(ds) == {"train", "test"}
    for s in songs:
        row = rows[s["dir"].name]
        t = s["truth"]
        assert row["synthetic"] is True
        assert abs(row["motion_offset"] - t["t0"]) < 1e-6
        assert row["num_frames"] == t["num_frames"]
        assert np.allclose(np.asarray(row["trans"]), s["motion"].trans, atol=1e-5)
        texts = [ln["text"] for ln in row["lyrics"] if ln["text"]]
        assert texts == [ln["text"] for ln in t["lines"]]


def test_choruses_repeat_music_with_varied_lyrics() -> None:
    """Every chorus plays the same phrase; its lyrics repeat only in part (the paper's argument
    that lyrics break the music's repetition)."""
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.lyrics import write_lyrics

    kept = changed = 0
    for seed in range(5):
        rng = np.random.default_rng(seed)
        plan = music.plan_song(rng, 150.0)
        choruses = [s for s in plan.sections if s.name == "chorus"]
        assert len(choruses) >= 2
        lines = write_lyrics(plan, rng)
        for sec in plan.sections:  # lines tile the vocal sections, never spill out of them
            inside = [ln for ln in lines if sec.start_bar <= ln.bar < sec.start_bar + sec.num_bars]
            assert all(ln.bar + ln.num_bars <= sec.start_bar + sec.num_bars for ln in inside)
            if sec.name in ("verse", "chorus", "bridge"):
                assert sum(ln.num_bars for ln in inside) == sec.num_bars
        assert all(a.end == b.start for a, b in zip(lines, lines[1:]))
        by_sec = [
            [ln.text for ln in lines if s.start_bar <= ln.bar < s.start_bar + s.num_bars] for s in choruses
        ]
        for later in by_sec[1:]:
            first = by_sec[0][: len(later)]  # a shorter chorus repeats the first one's start
            assert later != first
            same = sum(a == b for a, b in zip(later, first))
            kept += same
            changed += len(later) - same
    assert kept > 0 and changed > 0
