"""Benchmark: how human is a dance, and does it still keep the beat and act out the words?

Models and data folders side by side, against **real dancers kept out of training** (AIST++
dancers :data:`justlmd.lmd_dataset.ingest.aistpp.HELD_OUT_DANCERS`, one of the two dancers of four genres;
``--aistpp``, default ``../shared/aistpp``). Printed as tables and written to ``--out`` as JSON.

1. **How human** (DESIGN §8): 5 s segments (150 frames) of joint positions; ``fid_k`` / ``fid_g``
   (corrected mode, 30 fps) and ``diversity`` against every segment of the held-out dancers, both
   sets z-scored by the real set's statistics. Real segments where a joint moves more than 0.8 m
   in one frame (fitting glitches) are dropped. Rows:

   * ``other real dancers``: ``--floor-segments`` random segments of the *training* dancers (raw
     AIST++, glitch segments dropped) — the floor at that size;
   * each ``--data NAME=DIR``: the ground-truth dances of the folder's test split (its first
     ``--seconds`` per song);
   * each ``--model NAME=PATH[@STEPS]``: a music-only dance of ``--seconds`` from each real
     recording (``--recordings``: the reserved chart songs of ``data/music/test`` with exact beats,
     and the recordings of ``--data``'s first folder's test split, beats estimated by the tracker).

2. **Beat lock on real recordings**: PLV of the motion beats to each song's own grid beside the
   mean to the other songs' grids (DESIGN §6), per model, and per tempo band from 80 to 190 BPM
   (the recordings plus MIDI songs rendered at 80, 100, 120, 140 and 160 BPM with exact beats);
   also with FACT's beat detector, a check that does not share the detector the pipeline's beat
   snapping aims at (``--model NAME=PATH,snap=0|1`` sets ``beat_snap``).
3. **Words**: lyric-gesture accuracy on the first data folder's test songs with their lyrics and
   music only (17 keywords, ``justlmd.lmd_dataset.core.gestures``).
4. **Pops and feet**: per-frame hand movement at 30 fps (99.9th percentile over all frames of all
   dances, and the 99th within ±3 frames of a lyric line's start or end), the same for the root's
   turn (degrees per frame), beside the held-out real dancers'; foot sliding (cm per planted
   frame) beside the ground truth's; the 3-frame judder (:func:`stutter`: 1.0 for smooth motion).

    python benchmarks/bench_human.py --model previous=runs/previous/lmd-synth-tiny \\
        --model new=pipelines/pretrained/lmd-synth-tiny --data lmd-synth3=data/lmd-synth3 \\
        --out benchmarks/results/human.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from justlmd.lmd_dataset.core.metrics import (  # noqa: E402
    beat_lock_or_nan,
    fid_and_diversity,
    root_turn_per_frame,
    segments,
)
from justlmd.lmd_dataset.core.skeleton import WINDOW_FRAMES  # noqa: E402
from justlmd.lmd_dataset.synth.quality import hand_steps, near_line_frames  # noqa: E402

GLITCH_M = 0.8
SWEEP_TEMPI = (80.0, 100.0, 120.0, 140.0, 160.0)
TEMPO_BANDS = ((80, 100), (100, 120), (120, 140), (140, 160), (160, 190))


def real_dancers(root: str, floor_segments: int, seed: int) -> dict:
    """Held-out reference segments, the floor sample of training dancers, and their pop figures;
    segments where a joint moves more than GLITCH_M in one frame (fitting glitches) are dropped."""
    from justlmd.lmd_dataset.core.easymocap import canonicalize
    from justlmd.lmd_dataset.core.kinematics import smpl_to_joints
    from justlmd.lmd_dataset.ingest.aistpp import HELD_OUT_DANCERS, read_npz, sequence_files

    ref, others, hand, turn = [], [], [], []
    for f in sequence_files(root):
        raw = read_npz(f)
        held = raw["dancer"] in HELD_OUT_DANCERS
        p, t, _ = canonicalize(raw["poses"], raw["trans"])
        j = smpl_to_joints(p, t)
        for s0 in range(0, j.shape[0] - WINDOW_FRAMES + 1, WINDOW_FRAMES):
            seg = j[s0 : s0 + WINDOW_FRAMES]
            if np.linalg.norm(np.diff(seg, axis=0), axis=-1).max() > GLITCH_M:
                continue
            (ref if held else others).append(seg)
            if held:  # pops of real dancers, on glitch-free segments only
                hand.append(hand_steps(seg))
                turn.append(root_turn_per_frame(p[s0 : s0 + WINDOW_FRAMES]))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(others), size=min(floor_segments, len(others)), replace=False)
    hand_all, turn_all = np.concatenate(hand), np.concatenate(turn)
    return {
        "reference": ref,
        "floor": [others[i] for i in pick],
        "pops": {
            "hand_p99": float(np.percentile(hand_all, 99)),
            "hand_p999": float(np.percentile(hand_all, 99.9)),
            "turn_p99": float(np.percentile(turn_all, 99)),
            "turn_p999": float(np.percentile(turn_all, 99.9)),
            "stutter_3": float(np.mean([stutter(seg) for seg in ref])),
        },
        "dancers": list(HELD_OUT_DANCERS),
    }


def human_row(reference: list[np.ndarray], segs: list[np.ndarray]) -> dict:
    out = {"segments": len(segs)}
    out.update({k: v for k, v in fid_and_diversity(reference, segs).items() if not k.endswith("_real")})
    return out


def load_test_split(data_dir: Path, seconds: float) -> list[dict]:
    """Test songs of an LMD-Synth folder: audio, lyric lines, ground-truth joints, beats, t0."""
    return load_songs(sorted((data_dir / "Songs_Test").iterdir()), seconds)


def load_songs(dirs: list[Path], seconds: float) -> list[dict]:
    """LMD-Synth song folders (``synth.json``, ``audio.wav`` and the motion fit, in
    ``output-smpl-3d/`` or beside them) -> audio, lyric lines, ground-truth joints, beats, t0;
    folders missing one of them are left out."""
    from justlmd.lmd_dataset.core.lyrics import LyricLine
    from justlmd.lmd_dataset.core.motion import Motion

    songs = []
    for d in dirs:
        truth = d / "synth.json"
        fit = d / "output-smpl-3d" / "smplfull.json"
        fit = fit if fit.is_file() else d / "smplfull.json"
        if not (truth.is_file() and fit.is_file() and (d / "audio.wav").is_file()):
            continue
        info = json.loads(truth.read_text(encoding="utf-8"))
        m = Motion.load(fit)
        n = min(m.num_frames, int(seconds * 30))
        songs.append({
            "id": d.name, "audio": d / "audio.wav", "t0": float(info["t0"]), "frames": n,
            "lines": [LyricLine(ln["text"], ln["start"], ln["end"]) for ln in info["lines"]],
            "gestures": [ln.get("gesture") for ln in info["lines"]],
            "joints": m.joints()[:n].astype(np.float64), "poses": m.poses[:n],
            "beats": np.asarray(info["beats"], np.float64), "tempo": float(info["tempo"]),
            "recording": info.get("source") == "recording",
        })  # fmt: skip
    return songs


def recordings(music_test: Path | None, synth_songs: list[dict], seconds: float) -> list[dict]:
    """Real recordings to dance to: chart songs (exact beats) and the data's test recordings."""
    from bench_quality import excerpt_start, load_test_songs

    from justlmd.lmd_dataset.core.music import load_audio

    out = []
    if music_test is not None and music_test.is_dir():
        for s in load_test_songs(music_test):
            y, sr = load_audio(s["audio"])
            start = excerpt_start(s["beats"], y.shape[0] / sr, seconds)
            out.append({"id": s["id"], "audio": s["audio"], "start": start, "beats": s["beats"],
                        "tempo": s["tempo"] or 60.0 / float(np.median(np.diff(s["beats"]))), "exact": True})  # fmt: skip
    for s in synth_songs:
        if s["recording"]:
            out.append({"id": s["id"], "audio": s["audio"], "start": s["t0"], "beats": s["beats"],
                        "tempo": s["tempo"], "exact": False})  # fmt: skip
    return out


def midi_sweep(tmp: Path, seconds: float, seed: int) -> list[dict]:
    """MIDI songs at fixed tempi with exact beats (rendered once)."""
    from justlmd.lmd_dataset.synth import music

    out = []
    for i, tempo in enumerate(SWEEP_TEMPI):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EE9, i]))
        plan = music.plan_song(rng, seconds + 8.0, tempo=tempo)
        path = tmp / f"sweep_{int(tempo)}.wav"
        music.render_song(plan, path)
        beats = plan.beat_times()
        out.append({"id": f"midi_{int(tempo)}bpm", "audio": path, "start": float(plan.lead_in), "beats": beats,
                    "tempo": tempo, "exact": True})  # fmt: skip
    return out


def dance_songs(
    pipe, songs: list[dict], seconds: float, seed: int, steps: int | None, lyrics: bool = False, **options
):
    """Joints (and poses) of one dance per song; ``lyrics`` uses each song's lyric lines;
    ``options``: ``guidance_scale`` / ``lyrics_guidance_scale`` / ``beat_snap`` (default: the pipeline's)."""
    import torch

    from justlmd.lmd_dataset.core.music import load_audio

    out = []
    for i, s in enumerate(songs):
        y, sr = load_audio(s["audio"])
        dur = min(seconds, s.get("frames", seconds * 30) / 30.0)
        res = pipe(
            y, s["lines"] if lyrics else None, sampling_rate=sr, start=s.get("start", s.get("t0")),
            duration=dur, num_inference_steps=steps, output_type="smpl",
            generator=torch.Generator().manual_seed(seed + i), **options,
        )  # fmt: skip
        out.append((np.asarray(res.joints[0], np.float64), np.asarray(res.poses[0], np.float64)))
    return out


def beat_part(dances: list[np.ndarray], songs: list[dict]) -> dict:
    """Per song: beat lock to its own grid and the mean to the other songs' grids; ``*_fact``
    the same with FACT's beat detector, a check that does not share the pipeline's beat snapping's
    detector (``lmd_dataset.core.beat_snap`` moves the Bailando detector's beats)."""
    grids = [(s["beats"] - s["start"]) * 30.0 for s in songs]
    per = {}
    for i, (j, s) in enumerate(zip(dances, songs)):
        own = beat_lock_or_nan(j, grids[i])
        other = np.nanmean([beat_lock_or_nan(j, g) for k, g in enumerate(grids) if k != i])
        own_f = beat_lock_or_nan(j, grids[i], beat_detector="fact")
        other_f = np.nanmean(
            [beat_lock_or_nan(j, g, beat_detector="fact") for k, g in enumerate(grids) if k != i]
        )
        per[s["id"]] = {"tempo": s["tempo"], "own": own, "other": float(other), "exact": s["exact"],
                        "own_fact": own_f, "other_fact": float(other_f)}  # fmt: skip
    return per


def _band_summary(per: dict) -> dict:
    bands = {}
    for lo, hi in TEMPO_BANDS:
        v = [r for r in per.values() if lo <= r["tempo"] < hi]
        if v:
            bands[f"{lo}-{hi}"] = {"own": float(np.nanmean([r["own"] for r in v])),
                                   "other": float(np.nanmean([r["other"] for r in v])), "songs": len(v)}  # fmt: skip
    return bands


def stutter(joints: np.ndarray, period: int = 3) -> float:
    """The largest of the ``period`` phase means of the mean joint speed over its overall mean:
    1.0 for smooth motion (real dancers: 1.01-1.03); a model that moves in steps of ``period``
    frames (its temporal patches) moves fastest on one phase (the bundled 3-frame-patch models:
    about 1.6-1.8, i.e. a 10 Hz judder)."""
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).mean(axis=1)
    n = len(speed) // period * period
    phases = speed[:n].reshape(-1, period).mean(axis=0)
    return float(phases.max() / max(phases.mean(), 1e-12))


def pops(dances: list[tuple[np.ndarray, np.ndarray]], songs: list[dict] | None = None) -> dict:
    """Hand and root-turn step percentiles; near lyric line boundaries when ``songs`` are given."""
    from justlmd.lmd_dataset.core.metrics import foot_sliding

    hand = np.concatenate([hand_steps(j) for j, _ in dances])
    turn = np.concatenate([root_turn_per_frame(p) for _, p in dances])
    out = {
        "stutter_3": float(np.mean([stutter(j) for j, _ in dances])),
        "hand_p999": float(np.percentile(hand, 99.9)), "hand_max": float(hand.max()),
        "turn_p999": float(np.percentile(turn, 99.9)), "turn_max": float(turn.max()),
        "foot_sliding_cm": float(np.mean([foot_sliding(j) for j, _ in dances])),
    }  # fmt: skip
    if songs is not None:
        near_h, near_t = [], []
        for (j, p), s in zip(dances, songs):
            idx = near_line_frames([(ln.start, ln.end) for ln in s["lines"]], s["t0"], j.shape[0] - 1)
            if idx.size:
                near_h.append(hand_steps(j)[idx])
                near_t.append(root_turn_per_frame(p)[idx])
        if near_h:
            h, t = np.concatenate(near_h), np.concatenate(near_t)
            out.update(near_line_hand_p99=float(np.percentile(h, 99)), near_line_hand_max=float(h.max()),
                       near_line_turn_p99=float(np.percentile(t, 99)), near_line_turn_max=float(t.max()))  # fmt: skip
    return out


def gesture_accuracy(dances, songs) -> float:
    from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy

    accs = []
    for (j, _), s in zip(dances, songs):
        lines = [{"text": ln.text, "start": ln.start, "end": ln.end, "gesture": g}
                 for ln, g in zip(s["lines"], s["gestures"])]  # fmt: skip
        a = lyric_gesture_accuracy(j, lines, t0=s["t0"])
        if a is not None:
            accs.append(a)
    return float(np.mean(accs)) if accs else float("nan")


def gesture_per_keyword(dances, songs) -> dict[str, list[int]]:
    """``{keyword: [hits, lines]}`` pooled over the songs (``lyric_gesture_hits``)."""
    from justlmd.lmd_dataset.core.metrics import lyric_gesture_hits

    pooled: dict[str, list[int]] = {}
    for (j, _), s in zip(dances, songs):
        lines = [{"text": ln.text, "start": ln.start, "end": ln.end, "gesture": g}
                 for ln, g in zip(s["lines"], s["gestures"])]  # fmt: skip
        for k, (h, t) in lyric_gesture_hits(j, lines, t0=s["t0"]).items():
            c = pooled.setdefault(k, [0, 0])
            c[0] += h
            c[1] += t
    return dict(sorted(pooled.items()))


def _f(v, nd: int = 1) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def print_tables(res: dict) -> None:
    print(f"\nHow human: against {res['real']['segments']} segments of held-out real dancers "
          f"({', '.join(res['real']['dancers'])}), 5 s each")  # fmt: skip
    print("| system | segments | FID_k | FID_g | Div_k | Div_g |\n|---|---:|---:|---:|---:|---:|")
    for name, r in res["human"].items():
        print(
            f"| {name} | {r['segments']} | {_f(r['fid_k'])} | {_f(r['fid_g'])} | {_f(r['div_k'])} | {_f(r['div_g'])} |"
        )
    print("\nBeat lock (PLV) on real recordings and MIDI songs, own grid / other songs' grids")
    bands = [f"{lo}-{hi}" for lo, hi in TEMPO_BANDS]
    print("| model | recordings own | other | ratio | " + " | ".join(f"{b} BPM" for b in bands)
          + " | recordings, FACT detector |")  # fmt: skip
    print("|---|---:|---:|---:|" + "---:|" * (len(bands) + 1))
    for name, r in res["beats"].items():
        cells = [f"{_f(r['bands'][b]['own'], 2)} / {_f(r['bands'][b]['other'], 2)}" if b in r["bands"] else "n/a"
                 for b in bands]  # fmt: skip
        if "own_fact" in r:
            cells.append(f"{_f(r['own_fact'], 3)} / {_f(r['other_fact'], 3)}")
        print(
            f"| {name} | {_f(r['own'], 3)} | {_f(r['other'], 3)} | {_f(r['own'] / r['other'], 2)}x | "
            + " | ".join(cells)
            + " |"
        )
    print("\nWords, pops and feet")
    print("| system | gesture acc. (lyrics) | music only | hand step p99.9 m | near-line hand p99 m | "
          "root turn p99.9 deg | near-line turn p99 deg | foot sliding cm | 3-frame judder |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")  # fmt: skip
    for name, r in res["words"].items():
        print(f"| {name} | {_f(100 * r['gesture_lyrics'])} % | {_f(100 * r['gesture_music_only'])} % | "
              f"{_f(r['pops']['hand_p999'], 3)} | {_f(r['pops'].get('near_line_hand_p99'), 3)} | "
              f"{_f(r['pops']['turn_p999'])} | {_f(r['pops'].get('near_line_turn_p99'))} | "
              f"{_f(r['pops']['foot_sliding_cm'], 3)} | {_f(r['pops'].get('stutter_3'), 2)} |")  # fmt: skip
    p = res["real"]["pops"]
    print(
        f"| real dancers (held out) | | | {_f(p['hand_p999'], 3)} | {_f(p['hand_p99'], 3)} (all frames) | "
        f"{_f(p['turn_p999'])} | {_f(p['turn_p99'])} (all frames) | | {_f(p.get('stutter_3'), 2)} |"
    )
    per_kw = {
        name: r["gesture_per_keyword"] for name, r in res["words"].items() if r.get("gesture_per_keyword")
    }
    if per_kw:
        kws = sorted({k for v in per_kw.values() for k in v})
        print("\nGesture accuracy per keyword (lines with the gesture, and no other / lines)")
        print("| model | " + " | ".join(kws) + " |\n|---|" + "---:|" * len(kws))
        for name, v in per_kw.items():
            print(f"| {name} | " + " | ".join(f"{v[k][0]}/{v[k][1]}" if k in v else "" for k in kws) + " |")


def parse_model_spec(spec: str, default_steps: int | None) -> tuple[str, str, int | None, dict]:
    """``NAME=PATH[@STEPS][,g=G][,gl=GL][,eta=E][,snap=0|1][,drift=M|none][,gi=START-END][,gil=START-END]`` -> name, path, steps,
    pipeline keyword arguments (guidance scales, DDIM ``eta``, ``beat_snap``, and ``foot_lock`` as a
    ``FootLockConfig`` whose ``max_drift`` is M metres, or None for ``none``; ``gi=START-END``:
    ``guidance_start`` / ``guidance_end``, the guided fraction of the steps; ``gil=START-END``: the
    same for the lyrics term alone, ``lyrics_guidance_start`` / ``lyrics_guidance_end``)."""
    name, _, rest = spec.partition("=")
    path, *opts = rest.split(",")
    path, at, n = path.rpartition("@") if "@" in path else (path, "", "")
    keys = {"g": "guidance_scale", "gl": "lyrics_guidance_scale", "eta": "eta", "snap": "beat_snap",
            "drift": "foot_lock", "gi": "guidance", "gil": "lyrics_guidance"}  # fmt: skip
    options: dict = {}
    for o in opts:
        k, _, v = o.partition("=")
        if k not in keys:
            raise SystemExit(
                f"--model {spec!r}: unknown option {k!r} (expected g=G, gl=GL, eta=E, snap=0|1, drift=M|none, gi=START-END or gil=START-END)"
            )
        if k == "snap":
            if v not in ("0", "1"):
                raise SystemExit(f"--model {spec!r}: snap must be 0 or 1, got {v!r}")
            options[keys[k]] = v == "1"
        elif k == "drift":
            from justlmd.lmd_dataset.core.foot_lock import FootLockConfig

            try:
                options[keys[k]] = FootLockConfig(max_drift=None if v == "none" else float(v))
            except ValueError as e:
                raise SystemExit(
                    f"--model {spec!r}: drift must be a positive number of metres or none ({e})"
                ) from None
        elif k in ("gi", "gil"):
            lo, _, hi = v.partition("-")
            try:
                options[f"{keys[k]}_start"], options[f"{keys[k]}_end"] = float(lo), float(hi)
            except ValueError:
                raise SystemExit(
                    f"--model {spec!r}: {k} must be START-END fractions, e.g. 0.2-1, got {v!r}"
                ) from None
        else:
            options[keys[k]] = float(v)
    return name, path, int(n) if at else default_steps, options


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=PATH[@STEPS][,g=G][,gl=GL][,eta=E][,snap=0|1][,drift=M|none][,gi=START-END][,gil=START-END]",
        help="a pipeline folder; @STEPS sampler steps, g= / gl= its guidance scales (default: the model's own, else 2 / 1), "
        "eta= its DDIM eta (default: the pipeline's), snap= the pipeline's beat_snap (default: the "
        "pipeline's default), drift= the foot lock's max_drift in metres or none (default: the lock's), gi= the guided "
        "fraction of the steps, guidance_start-guidance_end (default: the model's own, else 0-1: every step), gil= the same for the lyrics term alone "
        "(default: as gi)",
    )
    ap.add_argument("--data", action="append", default=[], metavar="NAME=DIR", help="an LMD-Synth folder")
    ap.add_argument("--aistpp", default="../shared/aistpp", help="AIST++ folder (motions/*.npz)")
    ap.add_argument("--music-test", default="data/music/test", help="chart songs with exact beats")
    ap.add_argument("--seconds", type=float, default=60.0, help="dance length per song (default 60)")
    ap.add_argument("--floor-segments", type=int, default=192, help="size of the 'other real dancers' row")
    ap.add_argument("--steps", type=int, default=None, help="sampler steps (default: each model's own)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--threads",
        default="auto",
        help="the pipelines' num_threads: N or auto (default; the CPUs left free)",
    )
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    if args.threads != "auto" and not (args.threads.isdigit() and int(args.threads) > 0):
        raise SystemExit(f"--threads: expected a whole number > 0 or 'auto', got {args.threads!r}")
    from justlmd.pipelines import LMDPipeline

    t_start = time.perf_counter()
    real = real_dancers(args.aistpp, args.floor_segments, args.seed)
    res: dict = {"real": {"segments": len(real["reference"]), "dancers": real["dancers"], "pops": real["pops"]},
                 "human": {}, "beats": {}, "words": {}, "settings": vars(args)}  # fmt: skip
    res["human"][f"other real dancers ({len(real['floor'])} segments)"] = human_row(
        real["reference"], real["floor"]
    )
    datas = [(n, Path(p)) for n, p in (d.split("=", 1) for d in args.data)]
    test_songs = load_test_split(datas[0][1], args.seconds) if datas else []
    for name, d in datas:
        songs = test_songs if d == datas[0][1] else load_test_split(d, args.seconds)
        segs = [s for song in songs for s in segments(song["joints"])]
        res["human"][f"{name} ground truth"] = human_row(real["reference"], segs)
        if d == datas[0][1]:
            gt = [(s["joints"], s["poses"].astype(np.float64)) for s in songs]
            res["words"][f"{name} ground truth"] = {
                "gesture_lyrics": gesture_accuracy(gt, songs), "gesture_music_only": float("nan"),
                "pops": pops(gt, songs),
            }  # fmt: skip
    recs = recordings(Path(args.music_test), test_songs, args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        sweep = midi_sweep(Path(tmp), 30.0, args.seed)
        for spec in args.model:
            name, path, steps, options = parse_model_spec(spec, args.steps)
            pipe = LMDPipeline.from_pretrained(path)
            pipe.set_progress_bar_config(disable=True)
            # A fixed count makes seeded dances the same whatever else the machine runs.
            pipe.num_threads = "auto" if args.threads == "auto" else int(args.threads)
            t0 = time.perf_counter()
            rec = dance_songs(pipe, recs, args.seconds, args.seed, steps, **options)
            res["human"][name] = human_row(real["reference"], [s for j, _ in rec for s in segments(j)])
            sw = dance_songs(pipe, sweep, 30.0, args.seed, steps, **options)
            per = beat_part([j for j, _ in rec], recs)
            per.update(beat_part([j for j, _ in sw], sweep))
            rec_only = [v for k, v in per.items() if not k.startswith("midi_")]
            res["beats"][name] = {
                "own": float(np.nanmean([r["own"] for r in rec_only])),
                "other": float(np.nanmean([r["other"] for r in rec_only])),
                "own_fact": float(np.nanmean([r["own_fact"] for r in rec_only])),
                "other_fact": float(np.nanmean([r["other_fact"] for r in rec_only])),
                "bands": _band_summary(per), "per_song": per,
            }  # fmt: skip
            with_lyrics = dance_songs(
                pipe, test_songs, args.seconds, args.seed, steps, lyrics=True, **options
            )
            res["words"][name] = {
                "gesture_lyrics": gesture_accuracy(with_lyrics, test_songs),
                "gesture_per_keyword": gesture_per_keyword(with_lyrics, test_songs),
                "gesture_music_only": gesture_accuracy(
                    dance_songs(pipe, test_songs, args.seconds, args.seed, steps, **options), test_songs),
                "pops": {**pops(rec), **{k: v for k, v in pops(with_lyrics, test_songs).items() if "near" in k}},
            }  # fmt: skip
            res["human"][name]["seconds"] = time.perf_counter() - t0
            print(f"[bench_human] {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    res["wall_seconds"] = time.perf_counter() - t_start
    print_tables(res)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=1, default=float) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
