"""Benchmark: editing dances with the bundled model (``LMDPipeline(motion=, motion_mask=,
continue_from=)``) on LMD-Synth 2 test songs (``data/lmd-synth2``, synthetic dances and lyrics).

Per song, over ``--seconds`` of dance from just before its first lyric line: a free dance (seed 0)
is the dance being edited; a second free dance (seed 1) is the reference. Edits (seed 1):

* ``keep_frames``: keep the first half, generate the second (in-betweening at one border);
* ``redance``: re-dance the middle third, keep the rest (two borders);
* ``continuation``: the first half as an earlier dance, continued by ``continue_from`` (2 s
  context); the pieces are concatenated;
* ``upper_body`` / ``lower_body``: keep that half of the body on every frame, re-dance the other.

Figures, per case (mean over songs):

* boundary ratio: the largest per-frame joint displacement within +-5 frames of a kept/generated
  border over the median per-frame displacement of the generated part (the issue's measure);
  ``free`` is the same number for the reference dance at the same frames (the model's own moves).
  For the body-part cases (no border in time) it is the largest displacement over the median of
  the whole dance. ``seam`` is the displacement across the border itself (frame b-1 to b).
* gesture accuracy (``justlmd.lmd_dataset.core.metrics.lyric_gesture_accuracy``) and BAS
  (``justlmd.lmd_dataset.core.metrics.beat_align_score``, music beats from ``synth.json``) of the generated
  span, beside the reference dance's on the same span.

    python benchmarks/bench_editing.py            # 8 songs x 12 s, DDIM 50 steps
    python benchmarks/bench_editing.py --quick    # 2 songs x 8 s, 10 steps
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
CASES = ("keep_frames", "redance", "continuation", "upper_body", "lower_body")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=BUNDLED)
    p.add_argument("--data", type=Path, default=REPO / "data" / "lmd-synth2")
    p.add_argument("--songs", type=int, default=8)
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "editing.json")
    a = p.parse_args(argv)
    if a.quick:
        a.songs, a.seconds, a.steps = 2, 8.0, 10
    return a


def jumps(joints: np.ndarray) -> np.ndarray:
    """(T-1,) the largest joint displacement (m) between consecutive frames."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(-1)


def border_ratio(joints: np.ndarray, borders: list[int], generated: np.ndarray) -> tuple[float, float]:
    j = jumps(joints)
    med = float(np.median(j[generated[1:] & generated[:-1]]))
    if not borders:
        return float(j.max() / med), float("nan")
    near = max(j[max(0, b - 6) : b + 5].max() for b in borders)
    seam = max(j[b - 1] for b in borders)
    return float(near / med), float(seam / med)


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from _machine import MachineProbe

    from justlmd.lmd_dataset.core.lyrics import lyrics_from_any
    from justlmd.lmd_dataset.core.metrics import beat_align_score, lyric_gesture_accuracy
    from justlmd.lmd_dataset.core.motion import features_to_joints
    from justlmd.lmd_dataset.core.music import load_audio
    from justlmd.pipelines import load_pipeline
    from justlmd.pipelines.editing import keep_frames, keep_joints, redance
    from justlmd.pipelines.evaluation import song_beat_frames

    probe = MachineProbe()
    t_all = time.time()
    pipe = load_pipeline(args.model)
    pipe.set_progress_bar_config(disable=True)
    folders = sorted(p for p in (args.data / "Songs_Test").iterdir() if (p / "synth.json").is_file())
    # alternate recordings and MIDI songs
    recs, midis = (
        [p for p in folders if p.name.startswith("rec")],
        [p for p in folders if p.name.startswith("synth")],
    )
    picked = [x for pair in zip(midis, recs) for x in pair][: args.songs]
    n = int(args.seconds * 30)
    half, third = n // 2, n // 3
    rows: dict[str, dict[str, list]] = {
        c: {k: [] for k in ("ratio", "free", "seam", "g", "g_free", "bas", "bas_free")} for c in CASES
    }
    per_song = []
    gen_seconds = 0.0
    for folder in picked:
        lines = lyrics_from_any(folder / "lyrics.lrc")
        start = max(0.0, round(min(ln.start for ln in lines) - 0.5, 2))
        y, sr = load_audio(folder / "audio.wav")
        song = {"audio": str(folder / "audio.wav"), "motion_offset": start}
        beats = song_beat_frames(song, y, sr, n)
        kw = dict(sampling_rate=sr, start=start, duration=n / 30, num_inference_steps=args.steps)

        def run(seed, y=y, lines=lines, kw=kw, **extra):
            nonlocal gen_seconds
            t0 = time.time()
            out = pipe(y, lines, generator=torch.Generator().manual_seed(seed), **{**kw, **extra})
            gen_seconds += time.time() - t0
            return out

        base = run(0)
        free = run(1).joints[0]
        results = {}
        results["keep_frames"] = (
            run(1, motion=base, motion_mask=keep_frames(0, half)).joints[0],
            [half],
            (half, n),
        )
        results["redance"] = (
            run(1, motion=base, motion_mask=redance(third / 30, 2 * third / 30)).joints[0],
            [third, 2 * third],
            (third, 2 * third),
        )
        prev = base.features[0, :half]
        cont = run(1, start=start + half / 30, duration=(n - half) / 30, continue_from=prev)
        joined = np.concatenate([features_to_joints(prev.astype(np.float64)), cont.joints[0]])
        results["continuation"] = (joined, [half], (half, n))
        results["upper_body"] = (
            run(1, motion=base, motion_mask=keep_joints("upper_body")).joints[0],
            [],
            (0, n),
        )
        results["lower_body"] = (
            run(1, motion=base, motion_mask=keep_joints("lower_body")).joints[0],
            [],
            (0, n),
        )
        song_row = {"song": folder.name, "start": start}
        for case, (joints, borders, (a, b)) in results.items():
            generated = np.zeros(n, bool)
            generated[a:b] = True
            ratio, seam = border_ratio(joints, borders, generated)
            free_ratio, _ = border_ratio(free, borders, generated)
            r = rows[case]
            r["ratio"].append(ratio)
            r["free"].append(free_ratio)
            r["seam"].append(seam)
            t0 = start + a / 30
            for key, j in (("g", joints), ("g_free", free)):
                acc = lyric_gesture_accuracy(j[a:b], lines, fps=30.0, t0=t0)
                r[key].append(acc)
            span_beats = beats - a
            for key, j in (("bas", joints), ("bas_free", free)):
                try:
                    r[key].append(beat_align_score(j[a:b], span_beats))
                except ValueError:
                    r[key].append(None)
            song_row[case] = {"ratio": ratio, "free_ratio": free_ratio, "seam": seam}
        per_song.append(song_row)
        print(f"{folder.name}: done ({time.time() - t_all:.0f} s)", flush=True)

    def mean(v):
        v = [x for x in v if x is not None and np.isfinite(x)]
        return float(np.mean(v)) if v else None

    table = {}
    for case, r in rows.items():
        pairs_g = [(x, y) for x, y in zip(r["g"], r["g_free"]) if x is not None and y is not None]
        table[case] = {
            "boundary_ratio": mean(r["ratio"]),
            "boundary_ratio_max": float(np.max(r["ratio"])),
            "boundary_ratio_free": mean(r["free"]),
            "seam_ratio": mean(r["seam"]),
            "gesture_accuracy": float(np.mean([p[0] for p in pairs_g])) if pairs_g else None,
            "gesture_accuracy_free": float(np.mean([p[1] for p in pairs_g])) if pairs_g else None,
            "gesture_songs": len(pairs_g),
            "bas": mean(r["bas"]),
            "bas_free": mean(r["bas_free"]),
        }

    def f(x, d=2):
        return "-" if x is None or not np.isfinite(x) else f"{x:.{d}f}"

    print(
        f"\nediting on {args.model.name}, {len(picked)} LMD-Synth 2 test songs x {args.seconds:g} s, DDIM {args.steps} steps"
    )
    print(
        "| case | boundary ratio (max) | free dance, same frames | seam | gesture acc. (free) | BAS (free) |"
    )
    print("|---|---|---|---|---|---|")
    for case, t in table.items():
        print(
            f"| {case} | {f(t['boundary_ratio'])} ({f(t['boundary_ratio_max'])}) | {f(t['boundary_ratio_free'])} | "
            f"{f(t['seam_ratio'])} | {f(t['gesture_accuracy'])} ({f(t['gesture_accuracy_free'])}, "
            f"{t['gesture_songs']} songs) | {f(t['bas'], 3)} ({f(t['bas_free'], 3)}) |"
        )
    result = {
        "benchmark": "editing",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "model": str(args.model.relative_to(REPO) if args.model.is_relative_to(REPO) else args.model),
        "songs": [s["song"] for s in per_song],
        "seconds": args.seconds,
        "steps": args.steps,
        "scheduler": type(pipe.scheduler).__name__,
        "command": "python benchmarks/bench_editing.py" + (" --quick" if args.quick else ""),
        "table": table,
        "per_song": per_song,
        "generation_seconds": gen_seconds,
        "wall_seconds": time.time() - t_all,
        "machine": probe.info(torch=torch.__version__),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out} ({time.time() - t_all:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
