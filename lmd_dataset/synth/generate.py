"""Generate LMD-Synth songs and data sets in the JustLMD raw layout.

One song folder holds exactly what a release song folder holds, plus a ground-truth sidecar:

* ``audio.wav`` — the rendered song (stereo, 18 kHz, 16-bit), a short silence and intro first;
* ``lyrics.lrc`` — one ``[mm:ss.xxx] text`` row per line, then an empty stamp where the singing
  ends (the release's silence marker);
* ``sliced.json`` — the release's 6 s lyric groups (``justlmd.lmd_dataset.core.lyrics.sliced_groups``);
* ``smplfull.json`` — the dance as an EasyMocap fit in camera space (a camera 2.2-2.9 m away,
  pitched down by 1-5 deg, so readers must level the ground as for the real fits); motion frame 0
  is the first LRC stamp, as in the release;
* ``synth.json`` — ground truth: ``tempo`` (BPM), ``beats`` / ``downbeats`` (seconds on the
  audio's clock), ``sections``, ``lines`` (``text``, ``start``, ``end``, ``gesture`` or null),
  ``synthetic: true``, ``seed`` and generation details (``t0``, ``num_frames``, ``fps``, ...).

The motion stored is already canonical (``justlmd.lmd_dataset.core.easymocap.canonicalize``), so reading the
fit back (``motion.smplfit_to_motion``) gives the generated motion to float32 precision.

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

from ..core.io_utils import atomic_dir, atomic_path
from ..core.keywords import GESTURE_DESCRIPTIONS, KEYWORDS
from . import music
from .lyrics import write_lyrics

GENERATOR_VERSION = "lmd-synth-2"
REAL_GENERATOR_VERSION = "lmd-synth-3"  # real AIST++ dancers (synth/real_dance.py)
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
    seed: int,
    duration_s: float,
    keyword_rate: float = 0.6,
    tempo: float | None = None,
    recording: str | os.PathLike | None = None,
    max_seconds: float | None = None,
    library=None,
) -> SynthSong:
    """Plan the music, write the lyrics and choreograph the dance of song ``seed`` (no files).

    The random streams of music, lyrics, dance and camera are independent children of ``seed``.
    With ``recording`` (a real audio file) the plan comes from the audio's estimated beats,
    bars, sections and loudness (:mod:`justlmd.lmd_dataset.synth.recording`, first ``max_seconds``
    only) instead of a MIDI arrangement; ``duration_s`` and ``tempo`` are then ignored. With
    ``library`` (a :class:`~justlmd.lmd_dataset.synth.real_dance.DanceLibrary`) real dancers dance
    (LMD-Synth 3, :func:`~justlmd.lmd_dataset.synth.real_dance.choreograph_real`) instead of the
    procedural dancer.

    Raises:
        justlmd.lmd_dataset.synth.recording.UnusableRecording: the recording has no usable pulse.
    """
    import torch

    from ..core.easymocap import canonicalize
    from ..core.motion import Motion
    from .dance import choreograph

    torch.set_num_threads(1)
    ss = np.random.SeedSequence(int(seed))
    r_music, r_lyrics, r_dance, r_cam = (np.random.default_rng(s) for s in ss.spawn(4))
    if recording is not None:
        from .recording import analyse_recording, plan_from_recording

        plan = plan_from_recording(analyse_recording(recording, max_seconds=max_seconds))
    else:
        plan = music.plan_song(r_music, duration_s, tempo=tempo)
    lines = write_lyrics(plan, r_lyrics, keyword_rate=keyword_rate)
    if library is not None:
        from .real_dance import choreograph_real

        res = choreograph_real(plan, lines, r_dance, library)
    else:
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
    recording: str | os.PathLike | None = None,
    max_seconds: float | None = None,
    recording_info: dict | None = None,
    library=None,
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
        recording: dance to this real recording instead of a MIDI song (its first
            ``max_seconds`` are converted to the release's audio format; ``vocals`` is ignored).
        recording_info: provenance recorded in ``synth.json`` (e.g. source package, licence).
        library: dance with these real dancers (LMD-Synth 3) instead of the procedural dancer.
    """
    from ..core.easymocap import write_smplfull
    from ..core.lyrics import DEFAULT_LAST_LINE_SECONDS, LyricLine, format_lrc, sliced_groups

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    song = synthesize(
        seed, duration_s, keyword_rate, tempo, recording=recording, max_seconds=max_seconds, library=library
    )
    plan, lines, motion = song.plan, song.lines, song.motion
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

    is_rec = plan.source == "recording"
    if is_rec:
        from .recording import write_release_audio

        write_release_audio(recording, out / "audio.wav", max_seconds=max_seconds)
    else:
        music.render_song(
            plan, out / "audio.wav", vocals=[(ln.text, ln.start, ln.end) for ln in lines] if vocals else None
        )

    gestures = [ln.gesture for ln in lines]
    truth = _ground_truth(song, seed, duration_s, vocals, recording, recording_info, library)
    _dump_json(out / "synth.json", truth, indent=1)
    return {
        "song": out.name,
        "seed": int(seed),
        "duration": plan.duration,
        "requested_seconds": _r(plan.duration) if is_rec else float(duration_s),
        "motion_seconds": motion.duration,
        "tempo": plan.tempo,
        "source": plan.source,
        "lines": len(lines),
        "keyword_lines": sum(g is not None for g in gestures),
        **_gesture_check(song),
    }


def _ground_truth(
    song, seed: int, duration_s: float, vocals: bool, recording, recording_info, library
) -> dict:
    """``synth.json``: the song's plan (beats, downbeats, sections, music), its lyric lines and
    gestures, the dancer and the camera."""
    plan, lines, res, motion = song.plan, song.lines, song.dance, song.motion
    distance, tilt = song.camera
    is_rec = plan.source == "recording"
    return {
        "synthetic": True,
        "generator": REAL_GENERATOR_VERSION if library is not None else GENERATOR_VERSION,
        "seed": int(seed),
        "source": plan.source,
        "dancer": _dancer_info(res, library),
        # Beats, downbeats and sections of a recording are estimates from the audio; MIDI
        # songs' are exact (note-on times).
        "estimated": bool(is_rec),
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
        "requested_seconds": _r(plan.duration) if is_rec else float(duration_s),
        "lead_in": float(plan.lead_in),
        "beats_per_bar": music.BEATS_PER_BAR,
        "energy": [_r(e, 3) for e in plan.energy] if plan.energy is not None else None,
        "recording": ({"file": Path(recording).name, **(recording_info or {})} if is_rec else None),
        "music": None
        if is_rec
        else {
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


def _dancer_info(res, library) -> dict:
    if library is None:
        return {"kind": "procedural"}
    from ..ingest.aistpp import CREDIT

    genres = sorted({m[1] for m in res.bar_moves if m is not None})
    pieces = sorted({m[0] for m in res.bar_moves if m is not None})
    return {"kind": "aistpp", "genre": genres[0] if genres else None, "pieces": pieces, "credit": CREDIT}


def _gesture_check(song: SynthSong, permutations: int = 20) -> dict:
    """Detector hits on the song's keyword lines (own gestures) and the mean hits with the
    gestures permuted among its keyword lines (seeded by the song, so deterministic)."""
    from ..core.metrics import lyric_gesture_accuracy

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
    recording: str | None = None
    max_seconds: float | None = None
    recording_info: dict | None = None
    aistpp: str | None = None
    exclude_dancers: tuple[str, ...] = ()


def _run_job(job: _Job, root: str) -> dict:
    from .recording import UnusableRecording

    folder = Path(root) / (TEST_DIR if job.split == "test" else TRAIN_DIR) / job.name
    try:
        with atomic_dir(folder, overwrite=True) as tmp:
            summary = generate_song(
                tmp,
                job.seed,
                job.duration,
                vocals=job.vocals,
                keyword_rate=job.keyword_rate,
                test_layout=job.split == "test",
                recording=job.recording,
                max_seconds=job.max_seconds,
                recording_info=job.recording_info,
                library=_library(job),
            )
    except (UnusableRecording, ValueError, FileNotFoundError, OSError) as exc:
        if job.recording is None:
            raise
        # A bad recording is skipped (and reported in the manifest); the rest of the set builds.
        return {"song": job.name, "split": job.split, "index": job.index, "skipped": True,
                "recording": job.recording, "reason": str(exc)}  # fmt: skip
    summary.update(song=job.name, split=job.split, index=job.index, recording=job.recording)
    return summary


def _library(job: _Job):
    if job.aistpp is None:
        return None
    from .real_dance import library_for

    return library_for(job.aistpp, job.exclude_dancers)


def _warm_up_before_fork(jobs: list[_Job]) -> None:
    """Work every worker would repeat, done once in this process before the pool forks: the real
    dance library is read once (the forked workers share it), and librosa's numba kernels are
    compiled here. Two workers compiling the same kernels at once write numba's on-disk cache
    concurrently, which was seen to leave a cache that segfaults every later process loading it."""
    real = next((j for j in jobs if j.aistpp is not None), None)
    if real is not None:
        _library(real)
    rec = next((j for j in jobs if j.recording is not None), None)
    if rec is not None:
        from .recording import UnusableRecording, analyse_recording

        try:
            analyse_recording(rec.recording, max_seconds=20.0)
        except (UnusableRecording, ValueError, OSError):
            pass  # the job itself reports it


def _manifest_info(music_dir: Path) -> dict[str, dict]:
    """Provenance of the recordings under ``music_dir`` by file name, from a ``manifest.json``
    in that folder or its parent (as ``scripts/fetch_music.sh`` writes it), else empty."""
    for cand in (music_dir / "manifest.json", music_dir.parent / "manifest.json"):
        if not cand.is_file():
            continue
        try:
            data = json.loads(cand.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        entries = data.get("files") or data.get("tracks") or data.get("songs") or []
        out = {}
        for e in entries if isinstance(entries, list) else []:
            if not isinstance(e, dict):
                continue
            name = e.get("path") or e.get("file") or e.get("name")
            if name:
                keep = ("source_package", "package", "package_version", "licence", "license", "title")
                out[Path(str(name)).name] = {k: e[k] for k in keep if k in e}
        return out
    return {}


def plan_recordings(
    music_dir: str | os.PathLike, seed: int, test_fraction: float, first_index: int
) -> list[tuple[int, str, str, int, str]]:
    """The recording songs of a data set: (index, name, split, song seed, file path) for every
    audio file under ``music_dir`` (sorted), indices from ``first_index``; ``test_fraction`` of
    them (deterministically by ``seed``) go to the test split."""
    from .recording import find_recordings

    files = find_recordings(music_dir)
    n = len(files)
    n_test = int(round(n * test_fraction))
    if n >= 3 and test_fraction > 0:
        n_test = max(1, n_test)
    order = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EC])).permutation(n)
    test = {int(i) for i in order[:n_test]}
    return [
        (first_index + i, f"rec{first_index + i:04d}", "test" if i in test else "train",
         song_seed(seed, first_index + i), str(f))
        for i, f in enumerate(files)
    ]  # fmt: skip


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


def _credit() -> str:
    from ..ingest.aistpp import CREDIT

    return CREDIT


def _readme(root: Path, seed: int, songs: list[dict], args: dict, real=None) -> str:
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
    recs = [s for s in songs if s.get("source") == "recording"]
    if recs:
        pk: dict[str, str] = {}
        for s in recs:
            name = s.get("source_package") or s.get("package") or "unknown package"
            lic = s.get("licence") or s.get("license") or "see the package's copyright file"
            if isinstance(lic, dict):  # scripts/fetch_music.sh: {"name", "copyright_file", ...}
                lic = lic.get("name", "?") + (
                    f" (`{lic['copyright_file']}`)" if lic.get("copyright_file") else ""
                )
            pk[name] = str(lic)
        prov = "\n".join(f"  - `{k}`: {v}" for k, v in sorted(pk.items()))
        music_txt = (
            f"the music of {len(songs) - len(recs)} songs is MIDI written by a program and rendered with the "
            f"General MIDI soundfont shipped in `pretty_midi` (exact beats); the music of {len(recs)} songs "
            "is **real recordings** (freely licensed game soundtracks installed from Debian packages), "
            "whose beats, downbeats and sections were **estimated** from the audio "
            '(`"estimated": true` in their `synth.json`). Recordings by package and licence:\n'
            + prov
            + "\n\n"
            "The lyrics are template sentences and the dances are procedural SMPL motion. It is not JustLMD "
            "and contains no recorded lyrics or motion capture."
        )
    else:
        music_txt = (
            "the music is MIDI written by a program and rendered with\nthe General MIDI soundfont shipped in "
            "`pretty_midi`, the lyrics are template sentences and the\ndances are procedural SMPL motion. It is "
            "not JustLMD and contains no recorded music, lyrics\nor motion capture."
        )
    version = GENERATOR_VERSION
    if real is not None:
        version = REAL_GENERATOR_VERSION
        import re

        music_txt = re.sub(r"the\s+dances\s+are\s+procedural\s+SMPL\s+motion",
                           "the dances are composed from real dance motion", music_txt)  # fmt: skip
        music_txt = re.sub(r"no\s+recorded\s+(music,\s+)?lyrics\s+or\s+motion\s+capture",
                           lambda m: f"no recorded {m.group(1) or ''}lyrics", music_txt)  # fmt: skip
        music_txt += (
            "\n\n**Dancers: real people (AIST++).** Every dance is made of pieces of professional dancers' "
            "SMPL fits from AIST++, chosen by tempo (one genre per song), time-warped so that the dancers' "
            "beats land on the song's beats, joined at phrase boundaries with cross-fades, with the "
            "procedural dancer's keyword gestures composited on keyword lines and the feet locked again "
            f"(`justlmd.lmd_dataset.synth.real_dance`). Dancers left out (kept to evaluate on): "
            f"{', '.join(real[1]) or 'none'}.\n\nCredit (CC BY 4.0): {_credit()}. The AIST Dance Video "
            "Database's videos and music are not used."
        )
    return f"""# LMD-Synth (synthetic data)

**The lyrics, the songs' compositions and the dance compositions in this folder are synthetic.**
It was generated by `justlmd synth` (LMD-Synth, {version}) with seed {seed}: {music_txt}

- songs: {len(songs)} ({n_train} in `{TRAIN_DIR}/`, {n_test} held out in `{TEST_DIR}/`)
- audio: {hours:.3f} h; motion: {motion_h:.3f} h at 30 fps
- lyric lines: {lines}, of which {kw} call for a gesture
- gesture detectors (`justlmd.lmd_dataset.core.metrics.lyric_gesture_accuracy`) on this set: the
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


def _readme_args(seed, tiny, hours, min_seconds, max_seconds, vocals, music_dir, real, keyword_rate) -> dict:
    """The command line the README shows for this set (placeholders for paths, so the README
    does not depend on where it was made)."""
    args = {"out": "DIR", "seed": seed}  # not the real path: the README must not depend on it
    if tiny:
        args["tiny"] = True
    else:
        args.update(hours=hours, min_seconds=min_seconds, max_seconds=max_seconds)
    if vocals:
        args["vocals"] = True
    if music_dir is not None:
        args["music"] = "MUSIC_DIR"
    if real is not None:
        args["aistpp"] = "AISTPP_DIR"
        if keyword_rate != 0.6:
            args["keyword_rate"] = keyword_rate
    return args


def _run_jobs(jobs: list, root: Path, workers: int, progress: bool) -> list[dict]:
    """Every song job, in ``workers`` processes (librosa's kernels compiled once before the
    fork: two workers compiling at once corrupted numba's cache), with a progress bar."""
    from tqdm.auto import tqdm

    results: list[dict] = []
    bar = tqdm(total=len(jobs), desc="LMD-Synth songs", unit="song", disable=not progress)
    if workers == 1:
        for job in jobs:
            results.append(_run_job(job, str(root)))
            bar.update(1)
    else:
        _warm_up_before_fork(jobs)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_job, job, str(root)) for job in jobs]
            for fut in as_completed(futures):
                results.append(fut.result())
                bar.update(1)
    bar.close()
    return results


def _manifest(seed: int, test_fraction: float, real, results: list[dict], info: dict, skipped: list) -> dict:
    """``manifest.json``: generator, seed, the dancers (and their credit), one entry per song."""
    return {
        "synthetic": True,
        "generator": REAL_GENERATOR_VERSION if real else GENERATOR_VERSION,
        "seed": int(seed),
        "test_fraction": test_fraction,
        "dancers": (
            {"kind": "aistpp", "excluded_dancers": list(real[1]), "credit": _credit()}
            if real
            else {"kind": "procedural"}
        ),  # fmt: skip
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
                    "source",
                    "lines",
                    "keyword_lines",
                )
            }
            | (
                {"recording": Path(r["recording"]).name, **(info.get(Path(r["recording"]).name) or {})}
                if r.get("recording")
                else {}
            )
            for r in results
        ],
        "skipped": skipped,
    }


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
    music_dir: str | os.PathLike | None = None,
    max_recording_seconds: float | None = 240.0,
    aistpp_dir: str | os.PathLike | None = None,
    exclude_dancers: tuple[str, ...] | None = None,
) -> dict:
    """Generate a data set under ``out`` (see the module docstring); returns a summary dict
    with ``songs`` (per-song summaries), ``skipped`` (recordings that could not be used, with
    the reason), ``seconds`` (audio) and ``wall_seconds``.

    ``hours`` of MIDI songs (0 for none) plus, with ``music_dir``, one song per real recording
    under it (first ``max_recording_seconds`` of each), danced on its estimated beats. With
    ``aistpp_dir`` (an AIST++ folder, :mod:`justlmd.lmd_dataset.ingest.aistpp`) every song is danced by
    real dancers (LMD-Synth 3), leaving out ``exclude_dancers`` (default
    :data:`~justlmd.lmd_dataset.ingest.aistpp.HELD_OUT_DANCERS`, kept for evaluation).

    Raises FileExistsError when ``out`` already holds a data set and ``overwrite`` is False;
    FileNotFoundError / ValueError for a missing ``music_dir`` or one without recordings.
    """

    root = Path(out)
    info: dict[str, dict] = {}
    real = None
    if aistpp_dir is not None:
        from ..ingest.aistpp import HELD_OUT_DANCERS, sequence_files

        sequence_files(aistpp_dir)  # fails early, naming the folder
        excl = tuple(HELD_OUT_DANCERS if exclude_dancers is None else exclude_dancers)
        real = (str(Path(aistpp_dir).resolve()), excl)
    for sub in (TRAIN_DIR, TEST_DIR):
        d = root / sub
        if d.exists() and any(d.iterdir()) and not overwrite:
            raise FileExistsError(f"{d} already holds songs; choose another --out or pass --overwrite")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    songs = (
        []
        if (hours == 0 and not tiny and music_dir is not None)
        else plan_dataset(hours, seed, min_seconds, max_seconds, test_fraction, tiny)
    )
    rk = {"aistpp": real[0], "exclude_dancers": real[1]} if real else {}
    jobs = [_Job(i, name, split, s, dur, vocals, keyword_rate, **rk) for i, name, split, s, dur in songs]
    if music_dir is not None:
        info.update(_manifest_info(Path(music_dir)))
        for i, name, split, s, path in plan_recordings(music_dir, seed, test_fraction, len(jobs)):
            jobs.append(_Job(i, name, split, s, 0.0, False, keyword_rate, path, max_recording_seconds,
                             info.get(Path(path).name), **rk))  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    if overwrite:
        import shutil

        for sub in (TRAIN_DIR, TEST_DIR):
            if (root / sub).exists():
                shutil.rmtree(root / sub)
    t_start = time.perf_counter()
    results = _run_jobs(jobs, root, workers, progress)
    wall = time.perf_counter() - t_start
    results.sort(key=lambda r: r["index"])
    skipped = [
        {"song": r["song"], "file": r["recording"], "reason": r["reason"]}
        for r in results
        if r.get("skipped")
    ]
    results = [r for r in results if not r.get("skipped")]
    for r in results:
        if r.get("recording"):
            r.update(info.get(Path(r["recording"]).name) or {})
    args = _readme_args(seed, tiny, hours, min_seconds, max_seconds, vocals, music_dir, real, keyword_rate)
    readme = _readme(root, seed, results, args, real)
    quality = None
    if real is not None and results:
        from .quality import card_section, real_dance_report
        from .real_dance import library_for

        quality = real_dance_report(root, library_for(*real))
        readme += "\n" + card_section(quality)
    with atomic_path(root / "README.md") as tmp:
        tmp.write_text(readme, encoding="utf-8")
    manifest = _manifest(seed, test_fraction, real, results, info, skipped)
    if quality is not None:
        manifest["quality"] = quality
    _dump_json(root / "manifest.json", manifest, indent=1)
    return {
        "songs": results,
        "skipped": skipped,
        "seconds": sum(r["duration"] for r in results),
        "wall_seconds": wall,
    }
