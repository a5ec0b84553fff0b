"""Regenerate the demo's clickable examples in ``demo/examples/`` (offline, reproducible).

    python demo/make_examples.py            # from the repository root

Runs the project's own ``justlmd synth --tiny --vocals --seed 2027`` (3 LMD-Synth songs of about
30 s with their timed lyrics, spoken over the music by espeak-ng) into a temporary folder, then
stores each song small: mono, 18 kHz, 16-bit FLAC next to its ``.lrc``, plus ``examples.json``
(title, seed, tempo, key, lyric lines) that ``demo/app.py`` reads to build its examples. The same
seed gives the same songs; everything in them is SYNTHETIC (no real music, lyrics or dance).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import soundfile as sf

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE / "examples"
SEED = 2027
SAMPLE_RATE = 18_000  # the synth's (and JustLMD's) rate: stored as is, no resampling
PITCH_CLASSES = ("C", "C#", "D", "Eb", "E", "F", "F#", "G", "Ab", "A", "Bb", "B")


def _synth(out: Path, seed: int) -> list[Path]:
    cmd = [sys.executable, "-m", "justlmd.cli", "synth", "--out", str(out), "--tiny", "--vocals",
           "--seed", str(seed), "--workers", "1", "--quiet"]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=HERE.parent)
    songs = sorted(p.parent for p in out.glob("Songs_*/*/synth.json"))
    if not songs:
        raise RuntimeError(f"justlmd synth wrote no songs under {out}")
    return sorted(songs, key=lambda p: p.name)


def _first_line(lrc: str) -> str:
    for row in lrc.splitlines():
        text = row.split("]", 1)[-1].strip()
        if row.startswith("[") and text:
            return text
    return ""


def make_examples(dest: Path = EXAMPLES, seed: int = SEED) -> list[dict]:
    """Write the example songs into ``dest`` and return the entries of ``examples.json``."""
    dest.mkdir(parents=True, exist_ok=True)
    entries = []
    with tempfile.TemporaryDirectory(prefix="justlmd-examples-") as tmp:
        for song in _synth(Path(tmp), seed):
            truth = json.loads((song / "synth.json").read_text(encoding="utf-8"))
            audio, sr = sf.read(song / "audio.wav", dtype="float32", always_2d=True)
            if sr != SAMPLE_RATE:
                raise RuntimeError(f"{song}: expected {SAMPLE_RATE} Hz audio from the synth, got {sr}")
            mono = audio.mean(axis=1)
            name = f"lmd_synth_{song.name}"
            sf.write(dest / f"{name}.flac", np.clip(mono, -1.0, 1.0), sr, subtype="PCM_16", format="FLAC")
            lrc = (song / "lyrics.lrc").read_text(encoding="utf-8")
            shutil.copyfile(song / "lyrics.lrc", dest / f"{name}.lrc")
            m = truth["music"]
            entries.append(
                {
                    "name": name,
                    "title": f"LMD-Synth song {song.name[-1]}",
                    "audio": f"{name}.flac",
                    "lyrics": f"{name}.lrc",
                    "label": f"synthetic, {truth['tempo']:.0f} BPM: \u201c{_first_line(lrc)}\u201d",
                    "key": f"{PITCH_CLASSES[m['key'] % 12]} {m['mode']}",
                    "seconds": round(len(mono) / sr, 2),
                    "tempo": truth["tempo"],
                    "lines": len(truth["lines"]),
                    "song_seed": truth["seed"],
                    "synthetic": True,
                }
            )
    manifest = {
        "generator": f"justlmd synth --tiny --vocals --seed {seed} (then mono 18 kHz FLAC)",
        "regenerate": "python demo/make_examples.py",
        "synthetic": True,
        "examples": entries,
    }
    (dest / "examples.json").write_text(
        json.dumps(manifest, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    return entries


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=EXAMPLES, help="destination folder (default: demo/examples)")
    p.add_argument("--seed", type=int, default=SEED, help="justlmd synth seed (default: %(default)s)")
    args = p.parse_args(argv)
    for e in make_examples(args.out, args.seed):
        size = (args.out / e["audio"]).stat().st_size
        print(f"{e['audio']}: {e['seconds']} s, {size / 1e3:.0f} kB, {e['lines']} lines - {e['label']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
