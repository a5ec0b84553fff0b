"""Real, freely licensed music recordings from Debian packages (issue 13, LMD-Synth 2).

``scripts/fetch_music.sh`` downloads the packages named in ``scripts/music_tracks.txt`` with
``apt-get download`` and unpacks them with ``dpkg-deb -x`` into a cache (nothing is installed),
then runs ``python -m justlmd.lmd_dataset.ingest.music_library build`` to lay out::

    <root>/train/<package>__<track>.<ext>      symlinks to the shipped game soundtracks
    <root>/test/<song_id>/audio.ogg            Frets on Fire song, all stems mixed to one file
    <root>/test/<song_id>/beats.json           exact beat grid from the chart's MIDI tempo map
    <root>/test/<song_id>/notes.mid, song.ini  the chart (symlinks), stems/ (symlinks)
    <root>/licences/<package>.copyright        each package's Debian copyright file
    <root>/manifest.json                       every file: split, package, version, licence, ...

The test songs are reserved for evaluation: never train on them.

``beats.json``::

    {"beats": [s, ...], "downbeats": [s, ...], "tempo": bpm (median), "source_package": str,
     "licence": str, "chart": "notes.mid", "offset_s": float, "estimated": false,
     "verification": {...}}   # optional, figures of the grid-vs-audio check

Chart time t (MIDI) is audio time ``t + offset_s``; ``offset_s`` is the ``delay`` (ms) of the
song's ``song.ini`` when it has one, else 0.

This module imports only numpy and the standard library at import time; the build step uses
soundfile, librosa and pretty_midi.
"""

from __future__ import annotations

import argparse
import configparser
import json
import math
import os
import re
import shutil
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

SPLITS = ("train", "test")
AUDIO_EXTS = (".ogg", ".wav", ".mp3", ".flac")
MANIFEST = "manifest.json"
BEATS = "beats.json"
MANIFEST_VERSION = 1
FOF_STEMS = ("song.ogg", "guitar.ogg", "rhythm.ogg", "drums.ogg")

__all__ = [
    "list_tracks",
    "load_beat_grid",
    "validate_beat_grid",
    "read_manifest",
    "write_manifest",
    "read_track_list",
    "chart_beat_grid",
    "verify_beat_grid",
    "build",
    "main",
]


# --------------------------------------------------------------------------------------------
# reading


def list_tracks(root: str | os.PathLike, split: str) -> list[Path]:
    """Audio files of one split, sorted.

    ``split="train"``: the files in ``<root>/train/``. ``split="test"``: the song folders in
    ``<root>/test/`` that hold a ``beats.json`` (load the grid with :func:`load_beat_grid`, the
    audio is ``<song_dir>/audio.ogg``). Returns ``[]`` when the folder does not exist.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    d = Path(root) / split
    if not d.is_dir():
        return []
    if split == "train":
        return sorted(p for p in d.iterdir() if p.suffix.lower() in AUDIO_EXTS and p.exists())
    return sorted(p for p in d.iterdir() if (p / BEATS).is_file())


def _err(path: Path, field: str, why: str) -> ValueError:
    return ValueError(f"{path}: field {field!r} {why}")


def _times(path: Path, grid: dict, field: str) -> list[float]:
    v = grid.get(field)
    if not isinstance(v, list):
        raise _err(path, field, f"must be a list of seconds, got {type(v).__name__}")
    out = []
    for i, t in enumerate(v):
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise _err(path, field, f"item {i} is not a finite number: {t!r}")
        if t < 0:
            raise _err(path, field, f"item {i} is negative: {t!r}")
        out.append(float(t))
    if any(b <= a for a, b in zip(out, out[1:])):
        raise _err(path, field, "must be strictly increasing")
    return out


def validate_beat_grid(grid: Any, path: str | os.PathLike = "beats.json") -> dict:
    """Check a beat-grid dict (the content of ``beats.json``); return it with float lists.

    Raises ``ValueError`` naming ``path`` and the offending field.
    """
    path = Path(path)
    if not isinstance(grid, dict):
        raise ValueError(f"{path}: must hold a JSON object, got {type(grid).__name__}")
    for field in (
        "beats",
        "downbeats",
        "tempo",
        "source_package",
        "licence",
        "chart",
        "offset_s",
        "estimated",
    ):
        if field not in grid:
            raise _err(path, field, "is missing")
    beats = _times(path, grid, "beats")
    if len(beats) < 2:
        raise _err(path, "beats", "needs at least 2 beats")
    downbeats = _times(path, grid, "downbeats")
    bset = np.asarray(beats)
    for i, t in enumerate(downbeats):
        if np.min(np.abs(bset - t)) > 1e-3:
            raise _err(path, "downbeats", f"item {i} ({t}) is not one of the beats")
    tempo = grid["tempo"]
    if isinstance(tempo, bool) or not isinstance(tempo, (int, float)) or not (0 < tempo < 1000):
        raise _err(path, "tempo", f"must be a BPM in (0, 1000), got {tempo!r}")
    for field in ("source_package", "licence", "chart"):
        if not isinstance(grid[field], str) or not grid[field]:
            raise _err(path, field, "must be a non-empty string")
    off = grid["offset_s"]
    if isinstance(off, bool) or not isinstance(off, (int, float)) or not math.isfinite(off):
        raise _err(path, "offset_s", f"must be a finite number of seconds, got {off!r}")
    if not isinstance(grid["estimated"], bool):
        raise _err(path, "estimated", f"must be true or false, got {grid['estimated']!r}")
    out = dict(grid)
    out.update(beats=beats, downbeats=downbeats, tempo=float(tempo), offset_s=float(off))
    return out


def load_beat_grid(song_dir: str | os.PathLike) -> dict:
    """Load and validate ``<song_dir>/beats.json`` (or a path to the JSON file itself).

    Returns the dict with ``beats``/``downbeats`` as lists of float seconds (audio time),
    ``tempo`` (median BPM), ``source_package``, ``licence``, ``chart``, ``offset_s``,
    ``estimated`` and, when present, ``verification``. Raises ``FileNotFoundError`` when the
    file is absent and ``ValueError`` (naming the file and field) on bad content.
    """
    p = Path(song_dir)
    if p.is_dir():
        p = p / BEATS
    if not p.is_file():
        raise FileNotFoundError(f"no beat grid at {p}")
    try:
        grid = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: not valid JSON ({e})") from e
    return validate_beat_grid(grid, p)


def read_manifest(root: str | os.PathLike) -> dict:
    """Read ``<root>/manifest.json``: ``{"version", "root", "files": [entry, ...], ...}``.

    Each entry has ``path`` (relative to root), ``split``, ``source_package``,
    ``package_version``, ``licence`` (``{"name", "copyright_file"}``), ``duration_s`` and, for
    train tracks, ``tempo_librosa``. Raises ``FileNotFoundError`` / ``ValueError``.
    """
    p = Path(root) / MANIFEST
    if not p.is_file():
        raise FileNotFoundError(f"no manifest at {p}")
    try:
        m = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: not valid JSON ({e})") from e
    if not isinstance(m, dict) or not isinstance(m.get("files"), list):
        raise ValueError(f"{p}: field 'files' must be a list")
    for i, f in enumerate(m["files"]):
        for k in ("path", "split", "source_package", "package_version", "licence", "duration_s"):
            if not isinstance(f, dict) or k not in f:
                raise ValueError(f"{p}: files[{i}] lacks field {k!r}")
        if f["split"] not in SPLITS:
            raise ValueError(f"{p}: files[{i}] field 'split' must be one of {SPLITS}")
    return m


def write_manifest(root: str | os.PathLike, files: Iterable[dict], **extra: Any) -> Path:
    """Write ``<root>/manifest.json`` (files sorted by path); returns its path."""
    files = sorted(files, key=lambda f: f["path"])
    m = {"version": MANIFEST_VERSION, **extra, "files": files}
    p = Path(root) / MANIFEST
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(m, indent=1) + "\n")
    tmp.replace(p)
    return p


# --------------------------------------------------------------------------------------------
# the track list


def read_track_list(path: str | os.PathLike) -> list[dict]:
    """Parse ``scripts/music_tracks.txt``: tab-separated ``split package path licence [# note]``."""
    rows = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cols = [c for c in line.split("\t")]
        cols = [c for c in cols if not c.startswith("#")]
        if len(cols) < 4:
            raise ValueError(f"{path}:{n}: needs 4 tab-separated columns, got {len(cols)}")
        split, pkg, rel, lic = (c.strip() for c in cols[:4])
        if split not in SPLITS:
            raise ValueError(f"{path}:{n}: split must be one of {SPLITS}, got {split!r}")
        rows.append({"split": split, "package": pkg, "path": rel, "licence": lic})
    return rows


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", s.strip()).strip("_").lower()


def train_name(pkg: str, rel: str) -> str:
    """``<package>__<track>.<ext>`` for a train track at ``rel`` inside ``pkg``."""
    stem, ext = os.path.splitext(os.path.basename(rel))
    return f"{pkg}__{_slug(stem)}{ext.lower()}"


def test_id(pkg: str, rel: str) -> str:
    """``<package>__<song>`` for a test song folder at ``rel`` inside ``pkg``."""
    return f"{pkg}__{_slug(os.path.basename(rel.rstrip('/')))}"


# --------------------------------------------------------------------------------------------
# beat grids from charts


def read_song_ini_delay(song_ini: str | os.PathLike) -> float:
    """The ``delay`` of a Frets on Fire ``song.ini`` in seconds (0 when absent)."""
    p = Path(song_ini)
    if not p.is_file():
        return 0.0
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    try:
        cp.read_string(p.read_text(errors="replace"))
    except configparser.Error:
        return 0.0
    for sec in cp.sections():
        v = cp[sec].get("delay")
        if v is not None:
            try:
                return float(v) / 1000.0
            except ValueError:
                return 0.0
    return 0.0


def chart_beat_grid(
    midi_path: str | os.PathLike, offset_s: float = 0.0, duration_s: float | None = None
) -> dict:
    """Beats, downbeats and median tempo from a MIDI file's tempo map and time signatures.

    Uses ``pretty_midi`` (``get_beats``/``get_downbeats`` honour tempo and meter changes; no
    time signature means 4/4). Times are shifted by ``offset_s`` and cut at ``duration_s``.
    """
    import pretty_midi

    pm = pretty_midi.PrettyMIDI(str(midi_path))
    beats = pm.get_beats() + offset_s
    downs = pm.get_downbeats() + offset_s
    keep = beats >= 0
    if duration_s is not None:
        keep &= beats <= duration_s
    beats = beats[keep]
    downs = downs[(downs >= 0) & ((downs <= duration_s) if duration_s is not None else True)]
    if len(beats) < 2:
        raise ValueError(f"{midi_path}: fewer than 2 beats in the chart")
    tempo = float(np.median(60.0 / np.diff(beats)))
    _, tempi = pm.get_tempo_changes()
    return {
        "beats": [round(float(t), 6) for t in beats],
        "downbeats": [round(float(t), 6) for t in downs],
        "tempo": round(tempo, 4),
        "n_tempo_changes": int(len(tempi)),
    }


def _f_measure(ref: np.ndarray, est: np.ndarray, window: float = 0.07, skip: float = 5.0) -> float:
    """Beat F-measure (one-to-one matches within ±window), ignoring the first ``skip`` s."""
    from ..core.metrics import beat_f_measure

    return beat_f_measure(est[est >= skip], ref[ref >= skip], window)


def verify_beat_grid(
    y: np.ndarray,
    sr: int,
    beats: list[float],
    notes: np.ndarray | None = None,
    y_notes: np.ndarray | None = None,
) -> dict:
    """Figures of a beat grid against audio (librosa onset strength; hop 256).

    - ``onset_beat_over_halfbeat``: mean onset strength at grid beats / at half-beat points
      (> 1: the audio's onsets fall on the beats more than between them),
    - ``best_shift_s``: grid shift in [-0.5, 0.5) beat that maximises onset strength at the beats
      (librosa's onset envelope itself lags an impulse by ~0.016 s),
    - ``f_measure_librosa``: F-measure (±70 ms) of librosa's beat tracker vs the grid, and
      ``f_measure_librosa_any_level`` the best over the grid at 1/2, 1 and 2 × its tempo,
    - with ``notes`` (chart note times) and ``y_notes`` (their stem): ``chart_notes_lag_s``, the
      shift of the notes that maximises the stem's onset strength.
    """
    import librosa

    hop = 256
    fps = sr / hop
    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    b = np.asarray(beats, float)

    def at(t):
        f = np.round(np.asarray(t) * fps).astype(int)
        f = f[(f >= 1) & (f < len(env) - 1)]
        return float(np.mean([env[i - 1 : i + 2].max() for i in f])) if len(f) else 0.0

    period = float(np.median(np.diff(b)))
    ratio = at(b) / max(at(b[:-1] + np.diff(b) / 2), 1e-9)
    shifts = np.arange(-0.5, 0.5, 0.02) * period
    best = float(shifts[int(np.argmax([at(b + s) for s in shifts]))])
    _, lb = librosa.beat.beat_track(onset_envelope=env, sr=sr, hop_length=hop, units="time")
    f1 = _f_measure(b, lb)
    half = b[::2]
    double = np.sort(np.concatenate([b, b[:-1] + np.diff(b) / 2]))
    out = {
        "onset_beat_over_halfbeat": round(ratio, 3),
        "best_shift_s": round(best, 3),
        "f_measure_librosa": round(f1, 3),
        "f_measure_librosa_any_level": round(max(f1, _f_measure(half, lb), _f_measure(double, lb)), 3),
    }
    if notes is not None and y_notes is not None and len(notes):
        e2 = librosa.onset.onset_strength(y=y_notes, sr=sr, hop_length=hop)
        sh = np.arange(-0.3, 0.3, 1 / fps)

        def at2(t):
            f = np.round(t * fps).astype(int)
            f = f[(f >= 0) & (f < len(e2))]
            return float(e2[f].mean()) if len(f) else 0.0

        sc = np.array([at2(notes + s) for s in sh])
        k = int(np.argmax(sc))
        out["chart_notes_lag_s"] = round(float(sh[k]), 3)
        out["chart_notes_peak_over_median"] = round(float(sc[k] / max(np.median(sc), 1e-9)), 3)
    return out


# --------------------------------------------------------------------------------------------
# building the library


def _audio_info(path: Path) -> float:
    import soundfile as sf

    info = sf.info(str(path))
    return round(info.frames / info.samplerate, 3)


def _librosa_tempo(path: Path, max_s: float = 180.0) -> float:
    import librosa

    y, sr = librosa.load(str(path), sr=22050, mono=True, duration=max_s)
    tempo, _ = librosa.beat.beat_track(y=y, sr=sr)
    return round(float(np.atleast_1d(tempo)[0]), 2)


def _rel_symlink(target: Path, link: Path) -> None:
    link.parent.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(target.resolve(), link.parent.resolve())
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == rel:
            return
        link.unlink()
    link.symlink_to(rel)


def _pkg_version(cache: Path, pkg: str) -> str:
    f = cache / "unpacked" / pkg / ".version"
    return f.read_text().strip() if f.is_file() else "unknown"


def _mix_stems(stems: list[Path]) -> tuple[np.ndarray, int]:
    """Sum the stems (padded to the longest), scaled down only if the sum would clip."""
    import soundfile as sf

    arrays, sr = [], None
    for s in stems:
        a, r = sf.read(str(s), dtype="float32", always_2d=True)
        if sr is None:
            sr = r
        elif r != sr:
            raise ValueError(f"{s}: sample rate {r} differs from {sr}")
        arrays.append(a)
    ch = max(a.shape[1] for a in arrays)
    n = max(a.shape[0] for a in arrays)
    mix = np.zeros((n, ch), np.float32)
    for a in arrays:
        if a.shape[1] != ch:
            a = np.repeat(a[:, :1], ch, axis=1)
        mix[: len(a)] += a
    peak = float(np.abs(mix).max())
    if peak > 0.99:
        mix *= 0.99 / peak
    return mix, int(sr)


def _build_test_song(src: Path, dst: Path, pkg: str, licence: str, force: bool = False) -> dict:
    import soundfile as sf

    dst.mkdir(parents=True, exist_ok=True)
    stems = [src / s for s in FOF_STEMS if (src / s).is_file()]
    if not stems:
        raise FileNotFoundError(f"{src}: no audio stems ({', '.join(FOF_STEMS)})")
    for s in stems:
        _rel_symlink(s, dst / "stems" / s.name)
    for f in ("notes.mid", "song.ini"):
        if (src / f).is_file():
            _rel_symlink(src / f, dst / f)
    audio = dst / "audio.ogg"
    if force or not audio.is_file():
        mix, sr = _mix_stems(stems)
        tmp = dst / "audio.tmp.ogg"
        # libsndfile's Vorbis encoder crashes on very large single writes: write in blocks
        with sf.SoundFile(str(tmp), "w", sr, mix.shape[1], format="OGG", subtype="VORBIS") as f:
            for i in range(0, len(mix), 32768):
                f.write(mix[i : i + 32768])
        tmp.replace(audio)
    if not force and (dst / BEATS).is_file():
        try:
            return load_beat_grid(dst)
        except ValueError:
            pass
    import librosa
    import pretty_midi

    offset = read_song_ini_delay(src / "song.ini")
    dur = _audio_info(audio)
    grid = chart_beat_grid(src / "notes.mid", offset_s=offset, duration_s=dur)
    y, sr = librosa.load(str(audio), sr=22050, mono=True)
    pm = pretty_midi.PrettyMIDI(str(src / "notes.mid"))
    notes = np.array(sorted({n.start for i in pm.instruments for n in i.notes})) + offset
    y_notes = None
    if (src / "guitar.ogg").is_file():
        y_notes, _ = librosa.load(str(src / "guitar.ogg"), sr=22050, mono=True)
    ver = verify_beat_grid(y, sr, grid["beats"], notes=notes, y_notes=y_notes)
    out = {
        "beats": grid["beats"],
        "downbeats": grid["downbeats"],
        "tempo": grid["tempo"],
        "source_package": pkg,
        "licence": licence,
        "chart": "notes.mid",
        "offset_s": offset,
        "estimated": False,
        "audio": "audio.ogg",
        "stems": [f"stems/{s.name}" for s in stems],
        "n_tempo_changes": grid["n_tempo_changes"],
        "verification": ver,
    }
    validate_beat_grid(out, dst / BEATS)
    (dst / BEATS).write_text(json.dumps(out, indent=1) + "\n")
    return out


def build(
    root: str | os.PathLike,
    cache: str | os.PathLike,
    tracks: str | os.PathLike,
    force: bool = False,
    log=print,
) -> dict:
    """Lay out ``root`` from the unpacked packages in ``<cache>/unpacked/<pkg>/`` (see module
    doc) and write the manifest. Idempotent: existing links, mixes, grids and tempo estimates
    of unchanged files are reused. Returns the manifest."""
    root, cache = Path(root), Path(cache)
    rows = read_track_list(tracks)
    old = {}
    if (root / MANIFEST).is_file():
        try:
            old = {f["path"]: f for f in read_manifest(root)["files"]}
        except (ValueError, FileNotFoundError):
            old = {}
    files, wanted_train = [], set()
    (root / "licences").mkdir(parents=True, exist_ok=True)
    for pkg in sorted({r["package"] for r in rows}):
        cp = cache / "unpacked" / pkg / "usr/share/doc" / pkg / "copyright"
        if not cp.is_file():
            raise FileNotFoundError(f"{cp}: copyright file of {pkg} missing (unpacked?)")
        shutil.copyfile(cp, root / "licences" / f"{pkg}.copyright")
    for r in rows:
        pkg, rel = r["package"], r["path"]
        src = cache / "unpacked" / pkg / rel
        if not src.exists():
            raise FileNotFoundError(f"{src}: listed in {tracks} but not in the unpacked {pkg}")
        lic = {
            "name": r["licence"],
            "copyright_file": f"licences/{pkg}.copyright",
            "package_copyright_path": f"/usr/share/doc/{pkg}/copyright",
        }
        base = {
            "split": r["split"],
            "source_package": pkg,
            "package_version": _pkg_version(cache, pkg),
            "licence": lic,
            "source_path": rel,
        }
        if r["split"] == "train":
            name = train_name(pkg, rel)
            wanted_train.add(name)
            link = root / "train" / name
            _rel_symlink(src, link)
            path = f"train/{name}"
            dur = _audio_info(link)
            prev = old.get(path, {})
            if not force and prev.get("duration_s") == dur and "tempo_librosa" in prev:
                tempo = prev["tempo_librosa"]
            else:
                tempo = _librosa_tempo(link)
                log(f"  tempo {tempo:6.1f} BPM  {path}")
            files.append({**base, "path": path, "duration_s": dur, "tempo_librosa": tempo})
        else:
            sid = test_id(pkg, rel)
            d = root / "test" / sid
            grid = _build_test_song(src, d, pkg, r["licence"], force=force)
            ver = grid.get("verification", {})
            log(f"  test {sid}: {grid['tempo']:.1f} BPM, {len(grid['beats'])} beats, {ver}")
            files.append(
                {
                    **base,
                    "path": f"test/{sid}/audio.ogg",
                    "duration_s": _audio_info(d / "audio.ogg"),
                    "tempo_chart": grid["tempo"],
                    "beats": f"test/{sid}/{BEATS}",
                    "chart": f"test/{sid}/notes.mid",
                    "stems": grid.get("stems", []),
                }
            )
    # drop stale train links that are no longer in the list
    if (root / "train").is_dir():
        for p in (root / "train").iterdir():
            if p.is_symlink() and p.name not in wanted_train:
                p.unlink()
    write_manifest(
        root,
        files,
        note="test/ is reserved for evaluation: never train on it",
        tracks_file=str(Path(tracks).name),
    )
    return read_manifest(root)


def _summary(m: dict) -> str:
    lines = []
    for split in SPLITS:
        fs = [f for f in m["files"] if f["split"] == split]
        mins = sum(f["duration_s"] for f in fs) / 60
        pk = sorted({f["source_package"] for f in fs})
        lines.append(f"{split}: {len(fs)} files, {mins:.1f} min, {len(pk)} packages")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m justlmd.lmd_dataset.ingest.music_library",
        description="Real music from Debian packages: build the library laid out by "
        "scripts/fetch_music.sh, or check/summarise an existing one.",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser(
        "build",
        help="link train tracks, mix test songs, write beats.json and manifest.json from unpacked packages",
    )
    b.add_argument("--root", required=True, help="destination, e.g. data/music")
    b.add_argument("--cache", required=True, help="folder with unpacked/<package>/ trees")
    b.add_argument("--tracks", required=True, help="track list (scripts/music_tracks.txt)")
    b.add_argument("--force", action="store_true", help="recompute mixes, grids and tempi")
    c = sub.add_parser("check", help="validate manifest.json and every beats.json; summarise")
    c.add_argument("--root", required=True)
    a = ap.parse_args(argv)
    if a.cmd == "build":
        m = build(a.root, a.cache, a.tracks, force=a.force)
        print(_summary(m))
        return 0
    m = read_manifest(a.root)
    for d in list_tracks(a.root, "test"):
        load_beat_grid(d)
    missing = [f["path"] for f in m["files"] if not (Path(a.root) / f["path"]).exists()]
    if missing:
        print(f"missing files: {missing}", file=sys.stderr)
        return 1
    print(_summary(m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
