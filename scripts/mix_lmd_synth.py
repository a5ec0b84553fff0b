"""Mix two LMD-Synth folders into one training folder (symbolic links, nothing copied).

The first folder is the main one: its training songs, its test split and its manifest (dancers,
credit) are kept. The second folder adds its training songs, prefixed ``mix_``, except those made
from a recording that is in the first folder's test split (so the test songs stay unheard).

    python scripts/mix_lmd_synth.py --main data/lmd-synth3 --add data/lmd-synth2 --out data/lmd-mix32
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

TRAIN, TEST = "Songs_Synth", "Songs_Test"


def _recording(song: Path) -> str | None:
    """The source recording's file name of a song folder (None for a MIDI-rendered song)."""
    try:
        meta = json.loads((song / "synth.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SystemExit(f"{song / 'synth.json'}: cannot read the song's ground truth ({e})") from None
    rec = meta.get("recording")
    return rec.get("file") if isinstance(rec, dict) else None


def _songs(folder: Path, split: str) -> list[Path]:
    d = folder / split
    if not d.is_dir():
        raise SystemExit(f"{folder}: no {split}/ folder (is it an LMD-Synth folder?)")
    return sorted(p for p in d.iterdir() if (p / "synth.json").is_file())


def mix(main: Path, add: Path, out: Path, max_added: int | None = None) -> dict:
    """Build ``out`` and return what it holds (song counts, what was left out); ``max_added``:
    at most this many of the second folder's songs, evenly spaced in name order."""
    if out.exists():
        raise SystemExit(f"{out}: already exists (remove it or choose another --out)")
    main_test = _songs(main, TEST)
    held = {r for r in (_recording(s) for s in main_test) if r}
    added, left_out = [], []
    for s in _songs(add, TRAIN):
        (left_out if _recording(s) in held else added).append(s)
    if max_added is not None and len(added) > max_added:
        step = len(added) / max_added
        added = [added[int(i * step)] for i in range(max_added)]
    (out / TRAIN).mkdir(parents=True)
    (out / TEST).mkdir()
    for s in _songs(main, TRAIN):
        (out / TRAIN / s.name).symlink_to(s.resolve(), target_is_directory=True)
    for s in added:
        (out / TRAIN / f"mix_{s.name}").symlink_to(s.resolve(), target_is_directory=True)
    for s in main_test:
        (out / TEST / s.name).symlink_to(s.resolve(), target_is_directory=True)
    manifest = json.loads((main / "manifest.json").read_text(encoding="utf-8"))
    info = {
        "main": str(main),
        "added": str(add),
        "main_train_songs": len(_songs(main, TRAIN)),
        "added_train_songs": len(added),
        "left_out_for_the_test_split": [s.name for s in left_out],
        "test_songs": len(main_test),
    }
    manifest["mixed"] = info
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--main", required=True, type=Path, help="the main LMD-Synth folder (its test split is kept)"
    )
    ap.add_argument(
        "--add", required=True, type=Path, help="the LMD-Synth folder whose training songs are added"
    )
    ap.add_argument("--out", required=True, type=Path, help="the mixed folder to create")
    ap.add_argument("--max-added", type=int, default=None, help="add at most this many songs (default: all)")
    args = ap.parse_args(argv)
    if args.max_added is not None and args.max_added < 1:
        ap.error(f"--max-added must be at least 1, got {args.max_added}")
    print(json.dumps(mix(args.main, args.add, args.out, args.max_added), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
