"""Benchmark: beat tracking against exact beats — the grid the dancer and the beat41 features use.

Two sets with exact beats:

* MIDI-rendered LMD-Synth songs (``--midi-songs`` of them, tempi drawn 80–160 BPM): beats and
  downbeats are MIDI note-on times.
* The reserved real recordings (``--music-test``, rhythm-game charts, see ``scripts/fetch_music.sh``).

Per tracker — EDGE's (``justlmd.lmd_dataset.core.music.beat_frames``, the ``edge35`` BEAT column) and the
``beat41`` one (``justlmd.lmd_dataset.core.music.estimate_beat_grid``, which ``justlmd synth --music`` also
dances to) — it prints the tempo ratio (tracked / true), the F-measure of the beats at ±70 ms
(the tracker's one-frame onset latency, 33 ms, is subtracted first), the F-measure allowing
half/double tempo ("any level"), the phase locking (PLV) of the tracked beats in the true grid,
and for the beat41 tracker the share of downbeats within ±70 ms of a true downbeat.

    python benchmarks/bench_beats.py --midi-songs 8 --out benchmarks/results/beats.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

LATENCY = 1.0 / 30  # seconds: onset-envelope latency of both trackers (tests/test_music.py)


def f_measure(est: np.ndarray, ref: np.ndarray, tol: float = 0.07) -> float:
    from justlmd.lmd_dataset.core.metrics import beat_f_measure

    return beat_f_measure(est, ref, tol)


def any_level(est: np.ndarray, ref: np.ndarray) -> float:
    """Best F-measure against the true grid, its half-time and its double-time versions."""
    double = np.sort(np.concatenate([ref, ref[:-1] + np.diff(ref) / 2]))
    return max(
        f_measure(est, ref), f_measure(est, ref[::2]), f_measure(est, ref[1::2]), f_measure(est, double)
    )


def plv(est: np.ndarray, ref: np.ndarray) -> float:
    from justlmd.lmd_dataset.core.metrics import phase_locking

    return phase_locking(est, ref)


def score(y: np.ndarray, sr: int, beats: np.ndarray, downbeats: np.ndarray | None, tempo: float) -> dict:
    from justlmd.lmd_dataset.core.music import beat_frames, estimate_beat_grid

    out = {}
    edge = beat_frames(y, sr).astype(np.float64) / 30.0 - LATENCY
    g = estimate_beat_grid(y, sr)
    fine = g.beat_times() - LATENCY
    span = (beats >= 0) & (beats <= len(y) / sr)
    ref = beats[span]
    for name, est, bpm in (("edge35", edge, 60.0 / np.median(np.diff(edge)) if len(edge) > 1 else 0.0),
                           ("beat41", fine, g.tempo)):  # fmt: skip
        out[name] = {
            "tempo_ratio": float(bpm / tempo) if tempo else float("nan"),
            "f_measure": f_measure(est, ref),
            "f_any_level": any_level(est, ref),
            "plv": plv(est, ref),
        }
    if downbeats is not None and len(downbeats):
        est_d = g.downbeat_times() - LATENCY
        d = np.min(np.abs(est_d[:, None] - downbeats[None]), axis=1)
        out["beat41"]["downbeats_within_70ms"] = float(np.mean(d < 0.07))
    return out


def midi_set(n: int, seed: int) -> list[tuple[str, dict]]:
    from justlmd.lmd_dataset.core.music import load_audio
    from justlmd.lmd_dataset.synth import music as sm

    rows = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(n):
            rng = np.random.default_rng([seed, i])
            plan = sm.plan_song(rng, 60.0, tempo=float(rng.uniform(80, 160)))
            path = Path(d) / f"s{i}.wav"
            sm.render_song(plan, path)
            y, sr = load_audio(path)
            rows.append(
                (
                    f"midi {plan.tempo:.0f} BPM",
                    score(y, sr, plan.beat_times(), plan.downbeat_times(), plan.tempo),
                )
            )
    return rows


def real_set(root: Path) -> list[tuple[str, dict]]:
    from justlmd.lmd_dataset.core.music import load_audio

    rows = []
    for d in sorted(p for p in root.iterdir() if (p / "beats.json").is_file()):
        g = json.loads((d / "beats.json").read_text())
        audio = [p for p in sorted(d.iterdir()) if p.suffix.lower() in (".ogg", ".wav", ".mp3", ".flac")]
        y, sr = load_audio(audio[0])
        rows.append(
            (
                f"{d.name} ({g['tempo']:.0f} BPM)",
                score(y, sr, np.asarray(g["beats"]), np.asarray(g["downbeats"]), g["tempo"]),
            )
        )
    return rows


def table(title: str, rows: list[tuple[str, dict]]) -> None:
    print(f"\n## {title}\n")
    print("| song | tracker | tempo ratio | F (±70 ms) | F any level | PLV in true grid | downbeats |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows:
        for t in ("edge35", "beat41"):
            v = r[t]
            db = v.get("downbeats_within_70ms")
            print(f"| {name} | {t} | {v['tempo_ratio']:.2f} | {v['f_measure']:.2f} | {v['f_any_level']:.2f} | "
                  f"{v['plv']:.2f} | {'' if db is None else f'{db:.0%}'} |")  # fmt: skip
    for t in ("edge35", "beat41"):
        m = {k: float(np.nanmean([r[t][k] for _, r in rows])) for k in ("f_measure", "f_any_level", "plv")}
        print(f"| **mean** | {t} | | {m['f_measure']:.2f} | {m['f_any_level']:.2f} | {m['plv']:.2f} | |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--midi-songs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--music-test", default="data/music/test")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    result = {"midi": midi_set(args.midi_songs, args.seed)}
    table("MIDI-rendered songs (exact beats)", result["midi"])
    root = Path(args.music_test)
    if root.is_dir():
        result["real"] = real_set(root)
        table("Reserved real recordings (chart beats)", result["real"])
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
