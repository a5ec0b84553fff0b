"""Generate LMD-Synth songs and data sets in the JustLMD raw layout.

One song folder holds exactly what a release song folder holds, plus a ground-truth sidecar:

* ``audio.wav`` — the rendered song (stereo, 18 kHz, 16-bit), a short silence and intro first;
* ``lyrics.lrc`` — one ``[mm:ss.xxx] text`` row per line, then an empty stamp where the singing
  ends (the release's silence marker);
* ``sliced.json`` — the release's 6 s lyric groups (``lmd_dataset.lyrics.sliced_groups``);
* ``smplfull.json`` — the dance as an EasyMocap fit in camera space (a camera 2.2-2.9 m away,
  pitched down by 1-5 deg, so readers must level the ground as for the real fits); motion frame 0
  is the first LRC stamp, as in the release;
* ``synth.json`` — ground truth: ``tempo`` (BPM), ``beats`` / ``downbeats`` (seconds on the
  audio's clock), ``sections``, ``lines`` (``text``, ``start``, ``end``, ``gesture`` or null),
  ``synthetic: true``, ``seed`` and generation details (``t0``, ``num_frames``, ``fps``, ...).

The motion stored is already canonical (``lmd_dataset.easymocap.canonicalize``), so reading the
fit back (``smplfit_to_motion``) gives the generated motion to float32 precision.

A data set (:func:`generate_dataset`) puts train/validation songs in ``Songs_Synth/`` and a
held-out test split in ``Songs_Test/`` (a fraction of the songs, 10 % by default; there, like in
the release, ``smplfull.json`` sits under ``output-smpl-3d/``), and a ``README.md`` saying the
data is synthetic. Per-song seeds are derived from ``(seed, index)``: the same seed gives
byte-identical files whatever the number of workers.
"""

from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io_utils import atomic_dir, atomic_path
from . import music
from .lyrics import GESTURE_DESCRIPTIONS, KEYWORDS, write_lyrics

GENERATOR_VERSION = "lmd-synth-1"
TRAIN_DIR, TEST_DIR = "Songs_Synth", "Songs_Test"
DEFAULT_TEST_FRACTION = 0.1
TINY_SONGS, TINY_SECONDS = 3, 30.0


def song_seed(seed: int, index: int) -> int:
    """The seed of song ``index`` of a data set generated with ``seed`` (a 32-bit integer)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def _dump_json(path: Path, obj, indent: int | None = None) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(
            json.dumps(obj, indent=indent, ensure_ascii=False) + ("\n" if indent else ""), encoding="utf-8"
        )


def _r(x: float, nd: int = 6) -> float:
    return float(round(float(x), nd))


@dataclass
class SynthSong:
    """A song's plan, lyrics and dance before anything is written.

    ``motion`` is the canonical motion (levelled, ground at 0, x/z centred) that ``smplfull.json``
    stores; ``dance`` holds the generator's raw output (incl. per-frame planted feet and gesture
    labels, in the same frame order); ``camera`` = (distance m, tilt deg) of the stored fit.
    """

    seed: int
    plan: music.SongPlan
    lines: list
    dance: object
    motion: object
    camera: tuple[float, float]


def synthesize(
    seed: int, duration_s: float, keyword_rate: float = 0.6, tempo: float | None = None
) -> SynthSong:
    """Plan the music, write the lyrics and choreograph the dance of song ``seed`` (no files).

    The random streams of music, lyrics, dance and camera are independent children of ``seed``.
    """
    import torch

    from ..easymocap import canonicalize
    from ..motion import Motion
    from .dance import choreograph

    torch.set_num_threads(1)
    ss = np.random.SeedSequence(int(seed))
    r_music, r_lyrics, r_dance, r_cam = (np.random.default_rng(s) for s in ss.spawn(4))
    plan = music.plan_song(r_music, duration_s, tempo=tempo)
    lines = write_lyrics(plan, r_lyrics, keyword_rate=keyword_rate)
    res = choreograph(plan, lines, r_dance)
    poses, trans, _ = canonicalize(res.poses, res.trans)
    motion = Motion(poses=poses, trans=trans, betas=np.zeros(10, dtype=np.float32))
    camera = (float(r_cam.uniform(2.2, 2.9)), float(r_cam.uniform(1.0, 5.0)))
    return SynthSong(int(seed), plan, lines, res, motion, camera)


def generate_song(
    out_dir: str | os.PathLike,
    seed: int,
    duration_s: float,
    vocals: bool = False,
    keyword_rate: float = 0.6,
    tempo: float | None = None,
    test_layout: bool = False,
) -> dict:
    """Write one song folder (see the module docstring) and return a summary dict.

    Args:
        out_dir: the song folder (created; files are written atomically).
        seed: fixes everything (same seed -> byte-identical files).
        duration_s: wanted length in seconds (rounded to whole bars; >= 8 bars).
        vocals: mix espeak-ng speaking each line at its time into the audio.
        keyword_rate: probability that a lyric line calls for a gesture.
        tempo: force the tempo (BPM, 80-160) instead of drawing it.
        test_layout: put ``smplfull.json`` under ``output-smpl-3d/`` (the release's test songs).
    """
    from ..easymocap import write_smplfull
    from ..lyrics import DEFAULT_LAST_LINE_SECONDS, LyricLine, format_lrc, sliced_groups

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    song = synthesize(seed, duration_s, keyword_rate, tempo)
    plan, lines, res, motion = song.plan, song.lines, song.dance, song.motion
    distance, tilt = song.camera
    smpl_path = out / "output-smpl-3d" / "smplfull.json" if test_layout else out / "smplfull.json"
    smpl_path.parent.mkdir(parents=True, exist_ok=True)
    write_smplfull(smpl_path, motion, camera_distance=distance, tilt_deg=tilt)

    lrc_lines = [LyricLine(ln.text, ln.start, ln.end) for ln in lines]
    # The release marks the end of the singing with an empty stamp.
    marker = lines[-1].end
    lrc_lines.append(LyricLine("", marker, marker + DEFAULT_LAST_LINE_SECONDS))
    with atomic_path(out / "lyrics.lrc") as tmp:
        tmp.write_text(format_lrc(lrc_lines), encoding="utf-8")
    _dump_json(out / "sliced.json", sliced_groups(lrc_lines), indent=4)

    music.render_song(
        plan, out / "audio.wav", vocals=[(ln.text, ln.start, ln.end) for ln in lines] if vocals else None
    )

    gestures = [ln.gesture for ln in lines]
    truth = {
        "synthetic": True,
        "generator": GENERATOR_VERSION,
        "seed": int(seed),
        "tempo": float(plan.tempo),
        "beats": [_r(t) for t in plan.beat_times()],
        "downbeats": [_r(t) for t in plan.downbeat_times()],
        "sections": [
            {
                "name": s.name,
                "start": _r(s.start),
                "end": _r(s.end),
                "start_bar": s.start_bar,
                "num_bars": s.num_bars,
            }
            for s in plan.sections
        ],  # fmt: skip
        "lines": [{"text": ln.text, "start": ln.start, "end": ln.end, "gesture": ln.gesture} for ln in lines],
        "keywords": list(KEYWORDS),
        "t0": float(res.t0),
        "fps": 30,
        "num_frames": int(motion.num_frames),
        "duration": _r(plan.duration),
        "requested_seconds": float(duration_s),
        "lead_in": float(plan.lead_in),
        "beats_per_bar": music.BEATS_PER_BAR,
        "music": {
            "key": plan.key,
            "mode": plan.mode,
            "groove": plan.groove,
            "bass": plan.bass_pattern,
            "chords": plan.chord_style,
            "programs": plan.programs,
            "vocals": bool(vocals),
        },  # fmt: skip
        "camera": {"distance": _r(distance, 4), "tilt_deg": _r(tilt, 4)},
        "moves": [None if m is None else list(m) for m in res.bar_moves],
    }
    _dump_json(out / "synth.json", truth, indent=1)
    return {
        "song": out.name,
        "seed": int(seed),
        "duration": plan.duration,
        "requested_seconds": float(duration_s),
        "motion_seconds": motion.duration,
        "tempo": plan.tempo,
        "lines": len(lines),
        "keyword_lines": sum(g is not None for g in gestures),
        **_gesture_check(song),
    }


def _gesture_check(song: SynthSong, permutations: int = 20) -> dict:
    """Detector hits on the song's keyword lines (own gestures) and the mean hits with the
    gestures permuted among its keyword lines (seeded by the song, so deterministic)."""
    from .gestures import lyric_gesture_accuracy

    joints = song.motion.joints()
    lines = [{"text": ln.text, "start": ln.start, "end": ln.end, "gesture": ln.gesture} for ln in song.lines]
    kw = [i for i, ln in enumerate(lines) if ln["gesture"]]
    if not kw:
        return {"gesture_hits": 0, "gesture_shuffled_hits": 0.0, "gesture_unchanged": 0.0}
    own = lyric_gesture_accuracy(joints, lines, t0=song.dance.t0) or 0.0
    rng = np.random.default_rng(np.random.SeedSequence([song.seed, 0x5F]))
    shuffled, same = [], []
    for _ in range(permutations):
        perm = rng.permutation(len(kw))
        mixed = [dict(ln) for ln in lines]
        for i, j in zip(kw, perm):
            mixed[i]["gesture"] = lines[kw[j]]["gesture"]
        shuffled.append(lyric_gesture_accuracy(joints, mixed, t0=song.dance.t0) or 0.0)
        same.append(np.mean([mixed[i]["gesture"] == lines[i]["gesture"] for i in kw]))
    return {
        "gesture_hits": int(round(own * len(kw))),
        "gesture_shuffled_hits": float(np.mean(shuffled)) * len(kw),
        # Chance level of the shuffled figure: lines whose gesture the permutation left unchanged.
        "gesture_unchanged": float(np.mean(same)) * len(kw),
    }


@dataclass(frozen=True)
class _Job:
    index: int
    name: str
    split: str
    seed: int
    duration: float
    vocals: bool
    keyword_rate: float


def _run_job(job: _Job, root: str) -> dict:
    folder = Path(root) / (TEST_DIR if job.split == "test" else TRAIN_DIR) / job.name
    with atomic_dir(folder, overwrite=True) as tmp:
        summary = generate_song(
            tmp,
            job.seed,
            job.duration,
            vocals=job.vocals,
            keyword_rate=job.keyword_rate,
            test_layout=job.split == "test",
        )
    summary.update(song=job.name, split=job.split, index=job.index)
    return summary


def plan_dataset(
    hours: float, seed: int, min_seconds: float = 30.0, max_seconds: float = 180.0,
    test_fraction: float = DEFAULT_TEST_FRACTION, tiny: bool = False,
) -> list[tuple[int, str, str, int, float]]:  # fmt: skip
    """The songs of a data set: (index, name, split, song seed, duration seconds) for each.

    Durations are drawn uniformly in ``[min_seconds, max_seconds]`` until they add up to
    ``hours``; ``round(n * test_fraction)`` songs (at least one when there are 3 or more) go to
    the test split. ``tiny`` is 3 songs of 30 s (one of them in the test split).
    """
    if tiny:
        durations = [TINY_SECONDS] * TINY_SONGS
    else:
        if not (math.isfinite(hours) and hours > 0):
            raise ValueError(f"--hours must be a positive number, got {hours}")
        if not (20.0 <= min_seconds <= max_seconds <= 1800.0):
            raise ValueError(
                f"song lengths must satisfy 20 <= min_seconds <= max_seconds <= 1800, got {min_seconds}, {max_seconds}"
            )
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD0]))
        durations, total = [], 0.0
        while total < hours * 3600.0 - 1e-6:
            d = float(np.round(rng.uniform(min_seconds, max_seconds), 1))
            durations.append(d)
            total += d
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be within [0, 1), got {test_fraction}")
    n = len(durations)
    n_test = int(round(n * test_fraction))
    if n >= 3 and test_fraction > 0:
        n_test = max(1, n_test)
    order = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E57])).permutation(n)
    test = {int(i) for i in order[:n_test]}
    return [
        (i, f"synth{i:04d}", "test" if i in test else "train", song_seed(seed, i), durations[i])
        for i in range(n)
    ]


def _readme(root: Path, seed: int, songs: list[dict], args: dict) -> str:
    n_train = sum(s["split"] == "train" for s in songs)
    n_test = len(songs) - n_train
    hours = sum(s["duration"] for s in songs) / 3600.0
    motion_h = sum(s["motion_seconds"] for s in songs) / 3600.0
    kw = sum(s["keyword_lines"] for s in songs)
    lines = sum(s["lines"] for s in songs)
    hits = sum(s["gesture_hits"] for s in songs)
    shuffled = sum(s["gesture_shuffled_hits"] for s in songs)
    acc = f"{100.0 * hits / kw:.1f} %" if kw else "n/a"
    acc_shuffled = f"{100.0 * shuffled / kw:.1f} %" if kw else "n/a"
    unchanged = sum(s["gesture_unchanged"] for s in songs)
    chance = f"{100.0 * unchanged / kw:.1f} %" if kw else "n/a"
    table = "\n".join(f"| `{k}` | {GESTURE_DESCRIPTIONS[k]} |" for k in KEYWORDS)
    opts = " ".join(
        f"--{k.replace('_', '-')}" + ("" if v is True else f" {v}")
        for k, v in args.items()
        if v not in (None, False)
    )
    return f"""# LMD-Synth (synthetic data)

**Everything in this folder is synthetic.** It was generated by `justlmd synth` (LMD-Synth,
{GENERATOR_VERSION}) with seed {seed}: the music is MIDI written by a program and rendered with
the General MIDI soundfont shipped in `pretty_midi`, the lyrics are template sentences and the
dances are procedural SMPL motion. It is not JustLMD and contains no recorded music, lyrics
or motion capture.

- songs: {len(songs)} ({n_train} in `{TRAIN_DIR}/`, {n_test} held out in `{TEST_DIR}/`)
- audio: {hours:.3f} h; motion: {motion_h:.3f} h at 30 fps
- lyric lines: {lines}, of which {kw} call for a gesture
- gesture detectors (`lmd_dataset.synth.gestures.lyric_gesture_accuracy`) on this set: the
  called-for gesture, and no other, is found on {acc} of the keyword lines; with the gestures
  shuffled among each song's keyword lines (20 permutations): {acc_shuffled}, where chance (the
  permutations leaving a line's gesture unchanged) is {chance}
- command: `justlmd synth {opts}`

Layout: the JustLMD raw layout (`audio.wav`, `lyrics.lrc`, `sliced.json`, `smplfull.json`;
in `{TEST_DIR}/` the fit sits under `output-smpl-3d/` as in the release) plus `synth.json`
per song with the ground truth: tempo, beat and downbeat times (seconds on the audio clock),
sections, and each lyric line with the gesture it calls for.

Gesture keywords (a line holds at most one; the dancer performs the gesture for the whole line):

| keyword | gesture |
|---|---|
{table}

Regenerate: the same command and seed give byte-identical files.
"""


def generate_dataset(
    out: str | os.PathLike,
    hours: float = 1.0,
    seed: int = 0,
    workers: int = 1,
    min_seconds: float = 30.0,
    max_seconds: float = 180.0,
    tiny: bool = False,
    vocals: bool = False,
    keyword_rate: float = 0.6,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    overwrite: bool = False,
    progress: bool = True,
) -> dict:
    """Generate a data set under ``out`` (see the module docstring); returns a summary dict
    with ``songs`` (per-song summaries), ``seconds`` (audio) and ``wall_seconds``.

    Raises FileExistsError when ``out`` already holds a data set and ``overwrite`` is False.
    """
    from tqdm.auto import tqdm

    root = Path(out)
    for sub in (TRAIN_DIR, TEST_DIR):
        d = root / sub
        if d.exists() and any(d.iterdir()) and not overwrite:
            raise FileExistsError(f"{d} already holds songs; choose another --out or pass --overwrite")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    songs = plan_dataset(hours, seed, min_seconds, max_seconds, test_fraction, tiny)
    jobs = [_Job(i, name, split, s, dur, vocals, keyword_rate) for i, name, split, s, dur in songs]
    root.mkdir(parents=True, exist_ok=True)
    if overwrite:
        import shutil

        for sub in (TRAIN_DIR, TEST_DIR):
            if (root / sub).exists():
                shutil.rmtree(root / sub)
    t_start = time.perf_counter()
    results: list[dict] = []
    bar = tqdm(total=len(jobs), desc="LMD-Synth songs", unit="song", disable=not progress)
    if workers == 1:
        for job in jobs:
            results.append(_run_job(job, str(root)))
            bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_job, job, str(root)) for job in jobs]
            for fut in as_completed(futures):
                results.append(fut.result())
                bar.update(1)
    bar.close()
    wall = time.perf_counter() - t_start
    results.sort(key=lambda r: r["index"])
    args = {"out": "DIR", "seed": seed}  # not the real path: the README must not depend on it
    if tiny:
        args["tiny"] = True
    else:
        args.update(hours=hours, min_seconds=min_seconds, max_seconds=max_seconds)
    if vocals:
        args["vocals"] = True
    with atomic_path(root / "README.md") as tmp:
        tmp.write_text(_readme(root, seed, results, args), encoding="utf-8")
    manifest = {
        "synthetic": True,
        "generator": GENERATOR_VERSION,
        "seed": int(seed),
        "test_fraction": test_fraction,
        "songs": [
            {
                k: r[k]
                for k in (
                    "song",
                    "split",
                    "seed",
                    "duration",
                    "requested_seconds",
                    "tempo",
                    "lines",
                    "keyword_lines",
                )
            }
            for r in results
        ],
    }
    _dump_json(root / "manifest.json", manifest, indent=1)
    return {"songs": results, "seconds": sum(r["duration"] for r in results), "wall_seconds": wall}
