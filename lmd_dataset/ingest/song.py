"""Add a new song to a JustLMD-layout folder: a dance video (or a music file), its EasyMocap fit
and hand-timed lyrics in, a song folder the builder reads with no special case out.

``justlmd ingest --video CLIP.mp4 --mocap DIR --lyrics SONG.lrc --out Songs_<group>/<Song>/``

What is written (DESIGN.md §2, the release's layout):

- ``audio.wav``: the whole soundtrack, untrimmed, extracted with the system ``ffmpeg``
  (``-vn -ac 2 -ar 18000 -c:a pcm_s16le``: the release's 18 kHz stereo; both configurable).
- ``smplfull.json``: one entry per frame keyed ``"000000"``, … with ``K``, ``R`` (identity),
  ``T`` (zeros) and ``annots`` = [the chosen person's ``id``, ``shapes``, ``poses``, ``Rh``,
  ``Th``], **in camera space, exactly as EasyMocap wrote it** (the builder converts to the world).
  Frame 0 is the first lyric time: motion frame ``f`` ↔ audio time ``t_first + f / 30``.
- ``lyrics.lrc``: the lyrics normalised by :func:`justlmd.lmd_dataset.core.lyrics.write_lrc` (sorted
  ``[mm:ss.xxx] text`` rows, offsets applied, metadata dropped), on the audio's clock.
- ``sliced.json``: the release's 6 s lyric groups (:func:`justlmd.lmd_dataset.core.lyrics.sliced_groups`:
  a group opens at a line and takes the lines starting less than 6 s after it), ``indent=4``
  like the release. The release's known defect of leaving out the last group is *not*
  reproduced: a new song keeps all its groups (a short song would otherwise get none).

The report (:class:`IngestReport`) is printed and written beside the folder as
``<out>.ingest.json`` (``Songs_2024/MySong.ingest.json``): outside the song folder so the folder
holds exactly the release's four files.

Choices (documented because they decide what ends up in the dataset):

- **Mocap input**: an EasyMocap ``mocap.py`` output folder (per-frame JSON files named by frame
  number, each either a list of people — ``easymocap.mytools.file_utils.write_smpl`` — or a dict
  with ``K``/``R``/``T``/``annots`` — the newer writer that ``smplfull/`` uses), or a merged
  ``smplfull.json``. See :func:`find_mocap` for where in a folder it looks.
- **Person**: ``person_id`` if given; else the id present in the most frames of the mocap. When
  the runner-up is visible in at least :data:`AMBIGUOUS_VISIBILITY` (90 %) as many frames (a
  duet, a tie), visibility does not decide and ingest refuses, naming the ids.
- **Frame numbers** come from the file names (or the merged file's keys); mocap frame ``k`` is
  video time ``k / fps``. Frames before ``round(t_first * fps)`` are dropped.
- **Gaps** (a missing frame file, or a frame without the person) inside the kept range are
  refused by default. With ``interpolate_gaps`` a gap of at most ``max_gap_frames`` frames
  (default :data:`DEFAULT_MAX_GAP_FRAMES`) is filled — rotations (``poses`` and ``Rh``) by
  quaternion slerp, ``Th`` linearly, ``shapes`` from the frame before — and reported. A gap at
  the very start of the kept range (no frame before it) is filled by holding the first frame.
- **Frame rate**: the video's own frame rate must equal ``fps`` (±0.01), and the mocap's frame
  span must match the video's frame count within max(1 s, 2 %). The layout is 30 fps: a mocap at
  another ``fps`` is resampled to 30 fps (slerp/lerp), with a warning.
- **End**: frames whose time would fall after the audio's end are dropped (warning); a motion
  that ends before the last lyric line starts is kept, with a warning.
- Everything is checked before anything is written; the folder is built in a temporary folder
  and renamed into place, so a refusal leaves nothing in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..core.io_utils import atomic_dir, atomic_path
from ..core.skeleton import FPS

__all__ = [
    "AMBIGUOUS_VISIBILITY",
    "DEFAULT_MAX_GAP_FRAMES",
    "IngestError",
    "IngestReport",
    "MocapFrames",
    "find_mocap",
    "read_mocap",
    "choose_person",
    "probe_media",
    "ingest_song",
    "report_path_for",
    "add_arguments",
    "run",
]

#: Gap length (frames) filled by ``interpolate_gaps`` when no limit is given: 1/3 s at 30 fps.
DEFAULT_MAX_GAP_FRAMES = 10
#: A runner-up visible in at least this fraction of the leader's frames makes the choice ambiguous.
AMBIGUOUS_VISIBILITY = 0.9
#: The mocap's frame span and the video's frame count must agree within max(these) frames.
FRAME_COUNT_TOLERANCE_S = 1.0
FRAME_COUNT_TOLERANCE_REL = 0.02
#: The video's frame rate must equal ``fps`` within this many frames per second.
FPS_TOLERANCE = 0.01
#: EasyMocap's blank camera (apps/calibration/create_blank_camera.py): focal = 1.2 * min(H, W).
BLANK_CAMERA_FOCAL_SCALE = 1.2
#: The release's intrinsics (1280x720 video), used only when neither the mocap nor a video says.
RELEASE_K = [[864.0, 0.0, 640.0], [0.0, 864.0, 360.0], [0.0, 0.0, 1.0]]

_FRAME_FILE_RE = re.compile(r"^(\d+)\.json$")
_IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
_ZEROS = [[0.0], [0.0], [0.0]]
_FIELDS = (("poses", 72), ("Rh", 3), ("Th", 3), ("shapes", 10))


class IngestError(ValueError):
    """Ingest refused its input; the message names the file, frame or field and what was expected."""


# ----------------------------------------------------------------------------------------------
# Media probing and audio extraction (system ffmpeg / ffprobe)


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise IngestError(
            f"'{name}' was not found on PATH; ingest needs FFmpeg's command-line tools "
            "(Debian/Ubuntu: apt-get install ffmpeg)"
        )
    return path


def _rate(value: str | None) -> float | None:
    """ffprobe's ``"30000/1001"`` -> 29.97; None for missing or ``"0/0"``."""
    if not value:
        return None
    try:
        r = Fraction(value)
    except (ValueError, ZeroDivisionError):
        return None
    return float(r) if r > 0 else None


def _float(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def probe_media(path: str | os.PathLike) -> dict[str, Any]:
    """Probe a media file with ``ffprobe -show_streams -show_format -of json``.

    Returns ``{"path", "duration" (s or None), "video": {fps, frames, duration, width, height} or
    None, "audio_streams": int, "audio": {sample_rate, channels, duration, codec} or None}``.
    Cover art (an attached picture in an mp3/m4a) does not count as video.

    Raises:
        FileNotFoundError: no such file. IngestError: ffprobe cannot read it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"media file not found: {path}")
    cmd = [_tool("ffprobe"), "-v", "error", "-show_streams", "-show_format", "-of", "json", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        msg = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit code {proc.returncode}"
        raise IngestError(f"{path}: ffprobe cannot read this file as audio/video ({msg})")
    try:
        info = json.loads(proc.stdout or "{}")
    except json.JSONDecodeError as exc:
        raise IngestError(f"{path}: ffprobe returned unreadable output ({exc})") from exc
    streams = info.get("streams") or []
    fmt = info.get("format") or {}
    videos = [
        s
        for s in streams
        if s.get("codec_type") == "video" and not (s.get("disposition") or {}).get("attached_pic")
    ]
    audios = [s for s in streams if s.get("codec_type") == "audio"]
    out: dict[str, Any] = {
        "path": str(path),
        "duration": _float(fmt.get("duration")),
        "video": None,
        "audio_streams": len(audios),
        "audio": None,
    }
    if videos:
        v = videos[0]
        fps = _rate(v.get("avg_frame_rate")) or _rate(v.get("r_frame_rate"))
        frames = v.get("nb_frames")
        out["video"] = {
            "fps": fps,
            "frames": int(frames) if frames not in (None, "", "N/A") and str(frames).isdigit() else None,
            "duration": _float(v.get("duration")) or out["duration"],
            "width": v.get("width"),
            "height": v.get("height"),
            "codec": v.get("codec_name"),
            "start_time": _float(v.get("start_time")),
        }
    if audios:
        a = audios[0]
        out["audio"] = {
            "sample_rate": int(a["sample_rate"]) if str(a.get("sample_rate", "")).isdigit() else None,
            "channels": a.get("channels"),
            "duration": _float(a.get("duration")) or out["duration"],
            "codec": a.get("codec_name"),
            "start_time": _float(a.get("start_time")),
        }
    return out


def _extract_audio(src: Path, dst: Path, sample_rate: int, channels: int) -> None:
    """First audio stream of ``src`` -> 16-bit PCM WAV at ``sample_rate`` Hz, ``channels`` channels."""
    cmd = [
        _tool("ffmpeg"), "-nostdin", "-hide_banner", "-v", "error", "-y", "-i", str(src),
        "-map", "0:a:0", "-vn", "-ac", str(channels), "-ar", str(sample_rate), "-c:a", "pcm_s16le",
        str(dst),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not dst.is_file() or dst.stat().st_size == 0:
        msg = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit code {proc.returncode}"
        raise IngestError(f"{src}: ffmpeg could not extract the audio track ({msg})")


# ----------------------------------------------------------------------------------------------
# Reading EasyMocap output


@dataclass
class MocapFrames:
    """EasyMocap output gathered per frame, before any choice.

    Attributes:
        frames: frame number -> list of people (dicts with ``id``, ``poses``, ``Rh``, ``Th``,
            ``shapes`` as stored), one entry per frame file / merged key.
        cameras: frame number -> ``{"K", "R", "T"}`` where the file stores a camera.
        source: the file or folder read.
        kind: ``"per-frame"`` or ``"merged"``.
        files: frame number -> file the frame came from (for messages).
    """

    frames: dict[int, list[dict]]
    cameras: dict[int, dict]
    source: str
    kind: str
    files: dict[int, str] = field(default_factory=dict)

    def where(self, frame: int) -> str:
        """Where a frame came from, for messages: its file, or the merged file and its key."""
        if self.kind == "merged":
            return f"{self.source}: frame {self.files.get(frame, frame)}"
        return self.files.get(frame, self.source)

    @property
    def span(self) -> int:
        """Frames covered from frame 0: last frame number + 1."""
        return max(self.frames) + 1 if self.frames else 0


def _frame_files(folder: Path) -> list[tuple[int, Path]]:
    out = []
    for p in folder.iterdir():
        m = _FRAME_FILE_RE.match(p.name)
        if m and p.is_file():
            out.append((int(m.group(1)), p))
    return sorted(out)


def _frame_folder(folder: Path, cameras: bool = True) -> Path | None:
    """``folder`` if it holds frame files, else (with ``cameras``) its single sub-folder that does
    (mocap.py writes one per camera: ``smpl/video/``). Several camera sub-folders: refuse."""
    if not folder.is_dir():
        return None
    if _frame_files(folder):
        return folder
    if not cameras:
        return None
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and _frame_files(p))
    if len(subs) > 1:
        names = ", ".join(p.name for p in subs)
        raise IngestError(
            f"{folder}: several camera folders with frame files ({names}); pass the one to use as --mocap"
        )
    return subs[0] if subs else None


def find_mocap(path: str | os.PathLike) -> tuple[str, Path]:
    """Locate EasyMocap's output: returns ``("merged", file)`` or ``("per-frame", folder)``.

    ``path`` may be a merged ``smplfull.json`` file, a folder of frame files (``000000.json`` …),
    or a folder above one. In a folder, the first of these that exists is taken:
    the folder's own frame files (or its one camera sub-folder when it is itself a ``smpl/`` or
    ``smplfull/`` folder); ``smplfull/[<camera>/]``; ``smpl/[<camera>/]``;
    ``output-smpl-3d/smplfull/[<camera>/]``; ``output-smpl-3d/smpl/[<camera>/]``;
    ``smplfull.json``; ``output-smpl-3d/smplfull.json``. (``smplfull/`` is preferred to
    ``smpl/``: mocap.py writes the full 72-d pose there; for a body-only SMPL fit they agree.)
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"mocap not found: {path}")
    if path.is_file():
        if path.suffix.lower() != ".json":
            raise IngestError(f"{path}: expected an EasyMocap smplfull.json or a folder of frame JSON files")
        return "merged", path
    # The folder itself is searched for camera sub-folders only when it is a smpl/ or smplfull/
    # folder: an output folder's other sub-folders (keypoints3d/, vertices/) hold frame files too.
    candidates = [
        (path, path.name in ("smpl", "smplfull")),
        (path / "smplfull", True),
        (path / "smpl", True),
        (path / "output-smpl-3d" / "smplfull", True),
        (path / "output-smpl-3d" / "smpl", True),
    ]
    for folder, cameras in candidates:
        found = _frame_folder(folder, cameras)
        if found is not None:
            return "per-frame", found
    for merged in (path / "smplfull.json", path / "output-smpl-3d" / "smplfull.json"):
        if merged.is_file():
            return "merged", merged
    raise IngestError(
        f"{path}: no EasyMocap output found (looked for frame files 000000.json … in it, in smplfull/, "
        "smpl/ and output-smpl-3d/{smplfull,smpl}/[<camera>/], and for smplfull.json)"
    )


def _load_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise IngestError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
    except UnicodeDecodeError as exc:
        raise IngestError(f"{path}: not UTF-8 text ({exc.reason})") from exc


def _people(entry: Any, where: str) -> tuple[list[dict], dict | None]:
    """One frame's stored value -> (people, camera or None). Accepts both EasyMocap writers."""
    camera = None
    if isinstance(entry, dict):
        if "annots" not in entry:
            raise IngestError(f"{where}: expected a list of people or an object with 'annots'")
        camera = {k: entry[k] for k in ("K", "R", "T") if k in entry} or None
        entry = entry["annots"]
    if not isinstance(entry, list):
        raise IngestError(f"{where}: 'annots' must be a list of people, got {type(entry).__name__}")
    people = []
    for i, person in enumerate(entry):
        if not isinstance(person, dict):
            raise IngestError(f"{where}: person {i} is not an object")
        person = dict(person)
        if "id" not in person and "personID" in person:  # older annotation files
            person["id"] = person.pop("personID")
        if "id" not in person:
            if len(entry) > 1:
                raise IngestError(f"{where}: {len(entry)} people and person {i} has no 'id'")
            person["id"] = 0  # EasyMocap's single-person writers use id 0
        people.append(person)
    ids = [str(p["id"]) for p in people]
    if len(set(ids)) != len(ids):
        raise IngestError(f"{where}: the same person id appears twice ({', '.join(ids)})")
    return people, camera


def read_mocap(path: str | os.PathLike) -> MocapFrames:
    """Read EasyMocap output (see :func:`find_mocap`) into :class:`MocapFrames`. Fields are not
    validated here, only the structure; the chosen person's fields are checked when used."""
    kind, where = find_mocap(path)
    frames: dict[int, list[dict]] = {}
    cameras: dict[int, dict] = {}
    files: dict[int, str] = {}
    if kind == "per-frame":
        for idx, fpath in _frame_files(where):
            if idx in frames:
                raise IngestError(f"{fpath}: frame {idx} appears twice (also {files[idx]})")
            people, cam = _people(_load_json(fpath), str(fpath))
            frames[idx], files[idx] = people, str(fpath)
            if cam:
                cameras[idx] = cam
    else:
        data = _load_json(where)
        if not isinstance(data, dict) or not data:
            raise IngestError(f"{where}: expected a non-empty JSON object keyed by frame index ('000000', …)")
        for key, entry in data.items():
            if not str(key).isdigit():
                raise IngestError(f"{where}: frame key {key!r} is not a frame number like '000000'")
            idx = int(key)
            if idx in frames:
                raise IngestError(f"{where}: frame {idx} appears twice (keys {files[idx]!r} and {key!r})")
            people, cam = _people(entry, f"{where}: frame {key}")
            frames[idx], files[idx] = people, str(key)
            if cam:
                cameras[idx] = cam
    return MocapFrames(frames=frames, cameras=cameras, source=str(where), kind=kind, files=files)


def choose_person(mocap: MocapFrames, person_id: str | int | None = None) -> tuple[Any, dict[str, int]]:
    """The person to keep and how many frames each id is visible in (``{str(id): frames}``).

    With ``person_id``: that id (compared as text, so ``"0"`` matches ``0``). Otherwise the id
    visible in the most frames, unless the runner-up is visible in at least
    :data:`AMBIGUOUS_VISIBILITY` as many frames (a tie, two dancers): then IngestError.
    Returns the id as stored (an int for EasyMocap).
    """
    counts: dict[str, int] = {}
    original: dict[str, Any] = {}
    for people in mocap.frames.values():
        for p in people:
            key = str(p["id"])
            counts[key] = counts.get(key, 0) + 1
            original.setdefault(key, p["id"])
    if not counts:
        raise IngestError(f"{mocap.source}: no person in any of its {len(mocap.frames)} frames")
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    listing = ", ".join(f"id {k}: {n} frames" for k, n in ranked)
    if person_id is not None:
        key = str(person_id)
        if key not in counts:
            raise IngestError(f"{mocap.source}: person id {key!r} is not in the mocap (present: {listing})")
        return original[key], counts
    best, n_best = ranked[0]
    if len(ranked) > 1 and ranked[1][1] >= AMBIGUOUS_VISIBILITY * n_best:
        raise IngestError(
            f"{mocap.source}: several people are visible in most frames ({listing}), so visibility "
            "does not decide who the dancer is; choose one with --person ID"
        )
    return original[best], counts


def _field(person: dict, name: str, n: int, where: str) -> np.ndarray:
    if name not in person:
        raise IngestError(f"{where}: missing field '{name}'")
    try:
        arr = np.asarray(person[name], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise IngestError(f"{where} field '{name}': expected {n} numbers") from exc
    if arr.size != n:
        hint = (
            " (a SMPL body fit stores 72; run mocap.py with --bodyonly, SMPL-H/SMPL-X poses are not supported)"
            if name == "poses"
            else ""
        )
        raise IngestError(f"{where} field '{name}': expected {n} numbers, got {arr.size}{hint}")
    if not np.isfinite(arr).all():
        raise IngestError(f"{where} field '{name}': contains NaN or inf")
    return arr


# ----------------------------------------------------------------------------------------------
# Interpolation (gap filling, resampling)


def _slerp_rows(arrays: dict[str, np.ndarray], i0: np.ndarray, i1: np.ndarray, t: np.ndarray) -> dict:
    """Row-wise: result[k] = interp(arrays[i0[k]], arrays[i1[k]], t[k])."""
    import torch

    from ..core.rotations import axis_angle_to_quaternion, quaternion_slerp, quaternion_to_axis_angle

    def rot(a: np.ndarray) -> np.ndarray:
        q0 = axis_angle_to_quaternion(torch.as_tensor(a[i0], dtype=torch.float64))
        q1 = axis_angle_to_quaternion(torch.as_tensor(a[i1], dtype=torch.float64))
        tt = torch.as_tensor(t, dtype=torch.float64).reshape(-1, *([1] * (q0.dim() - 1)))
        return quaternion_to_axis_angle(quaternion_slerp(q0, q1, tt)).numpy()

    n = len(t)
    return {
        "poses": rot(arrays["poses"].reshape(-1, 24, 3)).reshape(n, 72),
        "Rh": rot(arrays["Rh"]),
        "Th": arrays["Th"][i0] * (1 - t)[:, None] + arrays["Th"][i1] * t[:, None],
        "shapes": arrays["shapes"][i0],
    }


# ----------------------------------------------------------------------------------------------
# The report


@dataclass
class IngestReport:
    """What ingest did for one song. Frames are 30 fps output frames unless named ``mocap_*``.

    Attributes:
        song: the song folder's name; out_dir: its path; report_path: where this report went.
        frames / seconds: length of the written motion (frames at 30 fps, seconds).
        first_lyric_time: seconds on the audio's clock of the first LRC stamp = motion frame 0.
        alignment_error: first_lyric_time - (first kept mocap frame) / fps, seconds (|.| <= 0.5/fps).
        mocap_frames: the mocap's frame span (last frame number + 1); mocap_fps: its frame rate.
        frames_trimmed: mocap frames dropped before the first lyric; frames_dropped_end: mocap
            frames after the last kept one (past the audio's end or after the person vanished).
        gaps_filled: one dict per filled gap: ``mocap_frame`` (first missing), ``frames``,
            ``method`` ("slerp" between neighbours or "hold" of the next frame at the start).
        frames_filled: total frames filled. lyric_lines: lines in the LRC (incl. empty-text
            stamps); sliced_groups: groups written to sliced.json.
        person_id: the id kept; people: frames each id is visible in over the whole mocap.
        audio: source, duration (s), sample_rate, channels of the written audio.wav.
        video: fps, frames, duration, width, height of the video, or None with --audio.
        mocap: source file/folder and kind. warnings: things a curator should look at.
    """

    song: str
    out_dir: str
    frames: int
    seconds: float
    fps: float
    first_lyric_time: float
    alignment_error: float
    mocap_frames: int
    mocap_fps: float
    frames_trimmed: int
    frames_dropped_end: int
    gaps_filled: list[dict]
    frames_filled: int
    lyric_lines: int
    sliced_groups: int
    person_id: Any
    people: dict[str, int]
    audio: dict[str, Any]
    video: dict[str, Any] | None
    mocap: dict[str, Any]
    warnings: list[str]
    files: list[str]
    report_path: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        """A few human-readable lines (what the CLI prints)."""
        lines = [
            f"ingested {self.song} -> {self.out_dir}",
            f"  motion: {self.frames} frames ({self.seconds:.2f} s at {self.fps:g} fps), person id "
            f"{self.person_id}, frame 0 = first lyric at {self.first_lyric_time:.3f} s",
            f"  mocap: {self.mocap_frames} frames at {self.mocap_fps:g} fps from {self.mocap['source']}; "
            f"{self.frames_trimmed} trimmed before the first lyric, {self.frames_dropped_end} after the end",
            f"  gaps filled: {len(self.gaps_filled)} ({self.frames_filled} frames)",
            f"  lyrics: {self.lyric_lines} lines, {self.sliced_groups} sliced groups; audio "
            f"{self.audio['duration']:.2f} s, {self.audio['sample_rate']} Hz, {self.audio['channels']} ch",
        ]
        for g in self.gaps_filled:
            lines.append(
                f"    filled mocap frames {g['mocap_frame']}..{g['mocap_frame'] + g['frames'] - 1} ({g['method']})"
            )
        lines += [f"  warning: {w}" for w in self.warnings]
        if self.report_path:
            lines.append(f"  report: {self.report_path}")
        return "\n".join(lines)


def report_path_for(out_dir: str | os.PathLike) -> Path:
    """``Songs_X/Song`` -> ``Songs_X/Song.ingest.json`` (beside the folder, not inside it)."""
    out_dir = Path(out_dir)
    return out_dir.parent / f"{out_dir.name}.ingest.json"


# ----------------------------------------------------------------------------------------------
# The job


def _check_camera(cam: dict, where: str) -> None:
    """The builder reads Th as camera space: refuse fits expressed in another frame."""
    for key, ref in (("R", np.eye(3)), ("T", np.zeros((3, 1)))):
        if key in cam:
            try:
                arr = np.asarray(cam[key], dtype=np.float64).reshape(ref.shape)
            except (TypeError, ValueError) as exc:
                raise IngestError(
                    f"{where}: field '{key}' must be a {ref.shape[0]}x{ref.shape[1]} matrix"
                ) from exc
            if not np.allclose(arr, ref, atol=1e-6):
                raise IngestError(
                    f"{where}: camera '{key}' is not the identity/zero of a monocular fit; the JustLMD layout "
                    "stores SMPL in camera space (R = I, T = 0)"
                )


def _k_matrix(mocap: MocapFrames, video: dict | None, warnings: list[str]) -> list[list[float]]:
    for idx in sorted(mocap.cameras):
        if "K" in mocap.cameras[idx]:
            try:
                return np.asarray(mocap.cameras[idx]["K"], dtype=np.float64).reshape(3, 3).tolist()
            except (TypeError, ValueError) as exc:
                raise IngestError(f"{mocap.where(idx)}: field 'K' must be a 3x3 matrix") from exc
    if video and video.get("width") and video.get("height"):
        w, h = float(video["width"]), float(video["height"])
        f = BLANK_CAMERA_FOCAL_SCALE * min(w, h)
        return [[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]]
    warnings.append("no camera intrinsics in the mocap and no video: K set to the release's 1280x720 camera")
    return [list(r) for r in RELEASE_K]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where mask is True."""
    runs, start = [], None
    for i, m in enumerate(mask.tolist() + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            runs.append((start, i))
            start = None
    return runs


def ingest_song(
    out_dir: str | os.PathLike,
    lyrics_path: str | os.PathLike,
    mocap_path: str | os.PathLike,
    video: str | os.PathLike | None = None,
    audio: str | os.PathLike | None = None,
    person_id: str | int | None = None,
    fps: float = 30.0,
    sample_rate: int = 18000,
    channels: int = 2,
    interpolate_gaps: bool = False,
    max_gap_frames: int | None = None,
    overwrite: bool = False,
    write_report: bool = True,
) -> IngestReport:
    """Build one JustLMD song folder ``out_dir`` (see the module docstring for every rule).

    Args:
        out_dir: the song folder to create, e.g. ``Songs_2024/MySong`` (its parent is the group).
        lyrics_path: timed lyrics (LRC; SRT/JSON also read) on the soundtrack's clock, seconds.
        mocap_path: EasyMocap output folder or merged ``smplfull.json`` (:func:`find_mocap`).
        video: the dance video the mocap was fitted on; its soundtrack becomes ``audio.wav``.
        audio: instead of ``video``, a music file (any format ffmpeg reads).
        person_id: the EasyMocap person id to keep; None = the one visible longest.
        fps: the mocap's (= the video's) frame rate; output is always 30 fps.
        sample_rate, channels: of the written ``audio.wav`` (the release: 18000 Hz, 2).
        interpolate_gaps: fill gaps of at most ``max_gap_frames`` (mocap frames) instead of refusing.
        max_gap_frames: limit for ``interpolate_gaps`` (default :data:`DEFAULT_MAX_GAP_FRAMES`);
            only meaningful with ``interpolate_gaps``.
        overwrite: replace an existing non-empty ``out_dir`` (and its report).
        write_report: also write ``<out_dir>.ingest.json``.

    Returns:
        The :class:`IngestReport`.

    Raises:
        IngestError (a ValueError) on every refusal listed in the module docstring;
        FileNotFoundError for a missing input; FileExistsError for an existing ``out_dir``.
    """
    from ..core.lyrics import format_lrc, parse_lrc, read_lyrics, sliced_groups, write_lrc
    from ..core.music import load_audio

    out_dir = Path(out_dir)
    warnings: list[str] = []
    max_gap = _check_arguments(out_dir, video, audio, fps, sample_rate, channels, interpolate_gaps, max_gap_frames,
                               overwrite)  # fmt: skip
    lyrics_path = Path(lyrics_path)
    if not lyrics_path.is_file():
        raise FileNotFoundError(f"lyrics file not found: {lyrics_path}")
    media_path = Path(video if video is not None else audio)
    vinfo = _check_media(media_path, video is not None, fps, warnings)  # 1
    mocap, pid, people = _check_mocap(mocap_path, person_id, media_path, vinfo, fps, warnings)  # 2
    # Syntax errors in the lyrics before the (slower) audio extraction. These unclipped lines
    # are what lyrics.lrc gets: a reader clips the last line to the audio itself, so writing the
    # clip would only add an explicit end stamp the release's files never have.
    file_lines = read_lyrics(lyrics_path)

    with tempfile.TemporaryDirectory(prefix="justlmd-ingest-") as work:
        wav = Path(work) / "audio.wav"
        _extract_audio(media_path, wav, int(sample_rate), int(channels))
        samples, sr = load_audio(wav, mono=False)
        audio_duration = samples.shape[-1] / float(sr)
        if not np.any(samples):
            warnings.append(f"the audio extracted from {media_path} is silent")
        del samples
        lines = _lyrics_on_the_audio(lyrics_path, media_path, audio_duration)  # 3
        t_first = min(ln.start for ln in lines)
        frames = _frames_to_keep(mocap, pid, lines, fps, audio_duration, warnings)  # 4
        arrays, ids, gaps = _gather_person(mocap, pid, frames, fps, max_gap, interpolate_gaps, warnings)  # 5
        arrays, ids = _to_30_fps(arrays, ids, frames, fps, warnings)  # 6
        smplfull = _release_smplfull(mocap, vinfo, arrays, ids, frames["n_out"], out_dir, warnings)  # 7
        # Grouped from the normalised text, so sliced.json is exactly what lyrics.lrc gives.
        sliced = sliced_groups(
            parse_lrc(format_lrc(file_lines), source=str(lyrics_path), sort=False), drop_last=False
        )

        # 8. Write atomically: everything was checked above.
        with atomic_dir(out_dir, overwrite=overwrite) as tmp:
            shutil.move(str(wav), str(tmp / "audio.wav"))
            write_lrc(tmp / "lyrics.lrc", file_lines)
            (tmp / "sliced.json").write_text(
                json.dumps(sliced, indent=4, ensure_ascii=False) + "\n", encoding="utf-8"
            )
            body = ",\n".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in smplfull.items())
            (tmp / "smplfull.json").write_text("{\n" + body + "\n}\n", encoding="utf-8")

    return _write_report(
        out_dir, frames, fps, t_first, mocap, gaps, lines, sliced, pid, people, media_path, audio_duration, sr,
        channels, vinfo, warnings, write_report,
    )  # fmt: skip


def _write_report(
    out_dir, frames, fps, t_first, mocap, gaps, lines, sliced, pid, people, media_path, audio_duration, sr,
    channels, vinfo, warnings, write_report,
) -> IngestReport:  # fmt: skip
    """The :class:`IngestReport` of a written song folder (and ``<out_dir>.ingest.json``)."""
    n_out, s0, s_end = frames["n_out"], frames["s0"], frames["s_end"]
    report = IngestReport(
        song=out_dir.name,
        out_dir=str(out_dir),
        frames=n_out,
        seconds=n_out / FPS,
        fps=float(FPS),
        first_lyric_time=float(t_first),
        alignment_error=float(t_first - s0 / fps),
        mocap_frames=mocap.span,
        mocap_fps=float(fps),
        frames_trimmed=s0,
        frames_dropped_end=max(0, mocap.span - 1 - s_end),
        gaps_filled=gaps,
        frames_filled=int(sum(g["frames"] for g in gaps)),
        lyric_lines=len(lines),
        sliced_groups=len(sliced),
        person_id=pid,
        people=people,
        audio={
            "source": str(media_path),
            "duration": audio_duration,
            "sample_rate": int(sr),
            "channels": int(channels),
        },
        video=None if vinfo is None else {"path": str(media_path), **vinfo},
        mocap={"source": mocap.source, "kind": mocap.kind},
        warnings=warnings,
        files=["audio.wav", "lyrics.lrc", "sliced.json", "smplfull.json"],
    )
    if write_report:
        rpath = report_path_for(out_dir)
        report.report_path = str(rpath)
        with atomic_path(rpath) as tmp:
            tmp.write_text(json.dumps(report.to_dict(), indent=2, default=str) + "\n", encoding="utf-8")
    return report


def _check_arguments(
    out_dir: Path, video, audio, fps, sample_rate, channels, interpolate_gaps, max_gap_frames, overwrite
) -> int:
    """The arguments themselves; returns the largest gap (mocap frames) that may be filled."""
    if (video is None) == (audio is None):
        raise IngestError("give exactly one of video (the dance clip) or audio (the music file)")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise IngestError(f"fps must be a positive number, got {fps!r}")
    if int(sample_rate) <= 0 or int(channels) <= 0:
        raise IngestError(f"sample_rate and channels must be positive, got {sample_rate} and {channels}")
    if max_gap_frames is not None and not interpolate_gaps:
        raise IngestError(
            "max_gap_frames only applies with interpolate_gaps (--interpolate-gaps --max-gap N)"
        )
    max_gap = (
        (DEFAULT_MAX_GAP_FRAMES if max_gap_frames is None else int(max_gap_frames)) if interpolate_gaps else 0
    )
    if max_gap < 0:
        raise IngestError(f"max_gap_frames must be >= 0, got {max_gap_frames}")
    if out_dir.exists() and not out_dir.is_dir():
        raise FileExistsError(f"{out_dir} exists and is not a folder")
    if out_dir.exists() and any(out_dir.iterdir()) and not overwrite:
        raise FileExistsError(f"{out_dir} exists and is not empty (pass --overwrite to replace it)")
    return max_gap


def _check_media(media_path: Path, is_video: bool, fps: float, warnings: list[str]) -> dict | None:
    """Step 1, media: a soundtrack must exist; the video's frame rate must be the mocap's.
    Returns the video stream's facts (None for a music file)."""
    media = probe_media(media_path)
    if media["audio"] is None:
        what = "video" if is_video else "file"
        raise IngestError(
            f"{media_path}: the {what} has no audio stream; ingest needs the song's soundtrack "
            "(give the music separately with --audio)"
        )
    if media["audio_streams"] > 1:
        warnings.append(f"{media_path} has {media['audio_streams']} audio streams; the first was used")
    vinfo = None
    if is_video:
        vinfo = media["video"]
        if vinfo is None:
            raise IngestError(f"{media_path}: no video stream (to ingest a music file, use --audio)")
        if vinfo["fps"] is None:
            raise IngestError(f"{media_path}: ffprobe reports no frame rate for the video stream")
        if abs(vinfo["fps"] - fps) > FPS_TOLERANCE:
            raise IngestError(
                f"{media_path}: the video runs at {vinfo['fps']:.3f} fps but --fps is {fps:g}; EasyMocap's frames "
                f"follow the video, so pass --fps {vinfo['fps']:.6g} (resampled to 30 fps) or re-encode the video "
                "at 30 fps (ffmpeg -i IN -r 30 OUT.mp4) and rerun EasyMocap on it"
            )
        # The wav starts at the audio stream's first sample and mocap frame 0 is the first video
        # frame: a container that delays one stream against the other shifts motion vs music.
        v0, a0 = vinfo.get("start_time"), media["audio"].get("start_time")
        if v0 is not None and a0 is not None and abs(a0 - v0) > 0.5 / fps:
            warnings.append(
                f"{media_path}: the audio stream starts {a0 - v0:+.3f} s after the video stream; the motion "
                "will be off by that much against the music (remux the video with the streams aligned)"
            )
    else:
        warnings.append("no video given: the mocap's frame count and rate were not checked against a video")
    return vinfo


def _check_mocap(
    mocap_path, person_id, media_path: Path, vinfo: dict | None, fps: float, warnings: list[str]
):
    """Step 2, mocap: structure, person, frame count against the video. Returns
    ``(mocap, person id, {id: frames} of everyone seen)``."""
    mocap = read_mocap(mocap_path)
    if not mocap.frames:
        raise IngestError(f"{mocap.source}: no frames")
    for idx, cam in mocap.cameras.items():
        _check_camera(cam, mocap.where(idx))
    pid, people = choose_person(mocap, person_id)
    if len(people) > 1:
        others = ", ".join(f"id {k} ({n} frames)" for k, n in people.items() if k != str(pid))
        warnings.append(f"kept person id {pid} ({people[str(pid)]} frames); also present: {others}")
    if vinfo is not None:
        vframes = vinfo["frames"]
        if vframes is None and vinfo["duration"] is not None:
            vframes = int(round(vinfo["duration"] * vinfo["fps"]))
        if vframes is None:
            raise IngestError(
                f"{media_path}: ffprobe reports neither a frame count nor a duration for the video"
            )
        tol = max(FRAME_COUNT_TOLERANCE_S * fps, FRAME_COUNT_TOLERANCE_REL * vframes)
        if abs(mocap.span - vframes) > tol:
            raise IngestError(
                f"{mocap.source}: the mocap has {mocap.span} frames ({mocap.span / fps:.2f} s at {fps:g} fps) but the "
                f"video {media_path} has {vframes} frames ({vframes / vinfo['fps']:.2f} s at {vinfo['fps']:.3f} fps); "
                f"they must agree within {tol:.0f} frames. Was EasyMocap run on this video, on all its frames?"
            )
    return mocap, pid, people


def _lyrics_on_the_audio(lyrics_path: Path, media_path: Path, audio_duration: float) -> list:
    """Step 3, lyrics on the audio's clock: every start must lie inside the audio."""
    from ..core.lyrics import read_lyrics

    try:
        lines = read_lyrics(lyrics_path, duration=audio_duration)
    except ValueError as exc:
        raise IngestError(f"lyrics outside the audio ({media_path}, {audio_duration:.3f} s): {exc}") from exc
    if not lines:
        raise IngestError(f"{lyrics_path}: no timed lyric lines")
    return lines


def _frames_to_keep(mocap, pid, lines: list, fps: float, audio_duration: float, warnings: list[str]) -> dict:
    """Step 4, which mocap frames: from the first lyric to the person's last frame or the
    audio's end. Returns ``present`` (frames with the person), ``s0`` / ``s_end`` (first and last
    mocap frame kept), ``n_out`` (30 fps output frames) and ``ratio`` (30 / fps)."""
    t_first = min(ln.start for ln in lines)
    present = sorted(k for k, ppl in mocap.frames.items() if any(str(p["id"]) == str(pid) for p in ppl))
    s0 = int(round(t_first * fps))
    s_last = present[-1]
    if s_last < s0:
        raise IngestError(
            f"{mocap.source}: person {pid}'s last frame is {s_last} ({s_last / fps:.2f} s) but the first lyric is at "
            f"{t_first:.3f} s (mocap frame {s0}); the motion must cover the lyrics"
        )
    ratio = FPS / fps
    n_avail = int(math.floor((s_last - s0) * ratio + 1e-9)) + 1
    n_audio = int(math.floor((audio_duration - t_first) * FPS + 1e-6))
    n_out = min(n_avail, n_audio)
    if n_out <= 0:
        raise IngestError(
            f"the first lyric ({t_first:.3f} s) leaves no audio for the motion ({audio_duration:.3f} s)"
        )
    if n_audio < n_avail:
        warnings.append(
            f"the motion continues past the end of the audio ({audio_duration:.3f} s); "
            f"{n_avail - n_audio} frames at the end were dropped"
        )
    s_end = s0 + int(math.ceil((n_out - 1) / ratio - 1e-9))  # last mocap frame needed
    s_end = min(s_end, s_last)
    last_lyric = max(ln.start for ln in lines)
    if t_first + n_out / FPS <= last_lyric:
        warnings.append(
            f"the motion ends at {t_first + n_out / FPS:.3f} s, before the last lyric line "
            f"({last_lyric:.3f} s); later lines have no motion"
        )

    return {"present": present, "s0": s0, "s_end": s_end, "n_out": n_out, "ratio": ratio}


def _gather_person(
    mocap, pid, frames: dict, fps: float, max_gap: int, interpolate_gaps: bool, warnings: list[str]
) -> tuple[dict[str, np.ndarray], list[Any], list[dict]]:
    """Step 5, the person's fields over ``[s0, s_end]``, widened to the nearest frames where the
    person is present on either side so a gap at an edge still has both neighbours; gaps held or
    slerped (or refused). Returns ``(fields, ids, gaps)`` over ``[s0, s_end]``."""
    present, s0, s_end, ratio = frames["present"], frames["s0"], frames["s_end"], frames["ratio"]
    g0 = max((k for k in present if k <= s0), default=s0)
    g1 = min(k for k in present if k >= s_end)
    span = g1 - g0 + 1
    arrays = {name: np.zeros((span, n)) for name, n in _FIELDS}
    have = np.zeros(span, dtype=bool)
    ids: list[Any] = [pid] * span
    for i in range(span):
        k = g0 + i
        person = next((p for p in mocap.frames.get(k, []) if str(p["id"]) == str(pid)), None)
        if person is None:
            continue
        where = f"{mocap.where(k)}, person {pid}"
        for name, n in _FIELDS:
            arrays[name][i] = _field(person, name, n, where)
        ids[i] = person["id"]
        have[i] = True
    gaps = []
    for a, b in _runs(~have):
        if g0 + b - 1 < s0 or g0 + a > s_end:
            continue  # entirely outside the frames kept
        length = b - a
        first_missing = g0 + a
        desc = (
            f"mocap frames {first_missing}..{g0 + b - 1} ({length} frames, "
            f"{first_missing / fps:.2f}-{(g0 + b) / fps:.2f} s in the video)"
        )
        if length > max_gap:
            if not interpolate_gaps:
                hint = "; short gaps can be filled with --interpolate-gaps [--max-gap N]"
            else:
                hint = f"; longer than the limit of {max_gap} frames (--max-gap)"
            raise IngestError(f"{mocap.source}: person {pid} is missing in {desc}{hint}")
        if a == 0:  # the person is never seen before the first lyric: hold their first frame
            for name in arrays:
                arrays[name][a:b] = arrays[name][b]
            method = "hold"
        else:
            t = (np.arange(a, b) - (a - 1)) / float(b - (a - 1))
            filled = _slerp_rows(arrays, np.full(length, a - 1), np.full(length, b), t)
            for name in arrays:
                arrays[name][a:b] = filled[name]
            method = "slerp"
        gaps.append(
            {
                "mocap_frame": first_missing,
                "frames": length,
                "method": method,
                "output_frame": max(0, int(math.floor((first_missing - s0) * ratio))),
            }
        )
    size = s_end - s0 + 1
    arrays = {k: v[s0 - g0 : s0 - g0 + size] for k, v in arrays.items()}
    ids = ids[s0 - g0 : s0 - g0 + size]
    if gaps:
        warnings.append(
            f"{sum(g['frames'] for g in gaps)} missing frames were interpolated in {len(gaps)} gap(s)"
        )

    return arrays, ids, gaps


def _to_30_fps(arrays: dict, ids: list, frames: dict, fps: float, warnings: list[str]) -> tuple[dict, list]:
    """Step 6, resample to 30 fps (slerp / lerp) when the mocap runs at another rate."""
    n_out, ratio = frames["n_out"], frames["ratio"]
    size = frames["s_end"] - frames["s0"] + 1
    if abs(fps - FPS) > 1e-9:
        pos = np.arange(n_out) / ratio
        i0 = np.minimum(np.floor(pos + 1e-9).astype(int), size - 1)
        i1 = np.minimum(i0 + 1, size - 1)
        t = np.clip(pos - i0, 0.0, 1.0)
        arrays = _slerp_rows(arrays, i0, i1, t)
        ids = [ids[i] for i in i0]
        warnings.append(f"the mocap ran at {fps:g} fps and was resampled to {FPS} fps (slerp/lerp)")
    else:
        arrays = {k: v[:n_out] for k, v in arrays.items()}
    if np.ptp(arrays["shapes"], axis=0).max() > 1e-6:
        warnings.append("the SMPL shape (betas) varies over the frames; the builder keeps the first frame's")

    return arrays, ids


def _release_smplfull(
    mocap, vinfo, arrays: dict, ids: list, n_out: int, out_dir: Path, warnings: list[str]
) -> dict:
    """Step 7, the release's ``smplfull.json`` (camera space, as fitted), checked by the reader."""
    from ..core.easymocap import parse_smplfull

    K = _k_matrix(mocap, vinfo, warnings)
    smplfull: dict[str, Any] = {}
    for f in range(n_out):
        smplfull[f"{f:06d}"] = {
            "K": K,
            "R": _IDENTITY,
            "T": _ZEROS,
            "annots": [
                {
                    "id": ids[f],
                    "shapes": [arrays["shapes"][f].tolist()],
                    "poses": [arrays["poses"][f].tolist()],
                    "Rh": [arrays["Rh"][f].tolist()],
                    "Th": [arrays["Th"][f].tolist()],
                }
            ],
        }
    parse_smplfull(smplfull, source=f"{out_dir / 'smplfull.json'} (about to be written)")
    return smplfull


# ----------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``justlmd ingest`` arguments."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--video", type=Path, help="the dance video EasyMocap was run on (its soundtrack is used)"
    )
    src.add_argument("--audio", type=Path, help="the music, when it is not taken from the video")
    parser.add_argument(
        "--mocap",
        type=Path,
        required=True,
        help="EasyMocap output: the mocap.py data folder, output-smpl-3d/, a folder of frame JSONs, or smplfull.json",
    )
    parser.add_argument(
        "--lyrics", type=Path, required=True, help="timed lyrics (.lrc) on the soundtrack's clock"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="song folder to create: Songs_<group>/<Song>/"
    )
    parser.add_argument(
        "--person", default=None, help="EasyMocap person id to keep (default: visible longest)"
    )
    parser.add_argument(
        "--fps", type=float, default=30.0, help="frame rate of the video and mocap (default 30)"
    )
    parser.add_argument(
        "--interpolate-gaps", action="store_true", help="fill short gaps (slerp) instead of refusing them"
    )
    parser.add_argument(
        "--max-gap",
        type=int,
        default=None,
        help=f"longest gap to fill, in mocap frames (with --interpolate-gaps; default {DEFAULT_MAX_GAP_FRAMES})",
    )
    parser.add_argument(
        "--sample-rate", type=int, default=18000, help="audio.wav sample rate in Hz (default 18000)"
    )
    parser.add_argument("--channels", type=int, default=2, help="audio.wav channels (default 2)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing song folder")


def run(args: argparse.Namespace) -> int:
    """Run ``justlmd ingest``; prints the report. Refusals raise (the CLI prints one line)."""
    report = ingest_song(
        args.out,
        lyrics_path=args.lyrics,
        mocap_path=args.mocap,
        video=args.video,
        audio=args.audio,
        person_id=args.person,
        fps=args.fps,
        sample_rate=args.sample_rate,
        channels=args.channels,
        interpolate_gaps=args.interpolate_gaps,
        max_gap_frames=args.max_gap,
        overwrite=args.overwrite,
    )
    print(report.summary())
    return 0
