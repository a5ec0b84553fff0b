"""JustLMD as a ``datasets`` builder: typed motion, audio and timed-lyrics features.

``data_dir`` is the root of a raw JustLMD download (or an LMD-Synth folder, same layout)::

    <data_dir>/Songs_2020/<song>/audio.wav          full track (the release: stereo, 18 kHz);
                                                    optional, see below
                                /lyrics.lrc         one line per row, ``[mm:ss.xxx] text``
                                /sliced.json        ``{"mm:ss.xxx": text}`` 6 s lyric groups
                                /smplfull.json      EasyMocap SMPL fit, 30 fps (or under
                                                    ``output-smpl-3d/``)
    <data_dir>/Songs_Test/<song>/...                the official test songs -> split "test"

Files the builder does not know (LMD-Synth's ``synth.json`` sidecar, videos, ...) are ignored.

**Audio is optional.** The public JustLMD release carries motion and lyrics but no ``audio.wav``
(the music is not redistributable). A song folder without it builds by default with
``has_audio = False``, ``audio = None`` and no music features (``music = None`` in ``clips`` /
``sliced`` rows, ``audio_duration = None`` in ``songs`` rows; ``datasets`` reads a missing
variable-length ``sliced`` music back as a bare ``nan``, so test ``has_audio``); lyric lines are
then not checked against an audio length. ``require_audio=True`` refuses such a folder instead (a
:class:`BadSongError`, or a skip with ``skip_bad_songs``). Adding the audio later (copying an
``audio.wav`` in, or ``justlmd ingest --audio``) changes :func:`cache_fingerprint`, so the next
build recomputes the song's rows with audio and music features.

Timing (DESIGN.md §2): motion frame 0 is the **first LRC timestamp** ``t0`` on the audio's
clock, frame ``f`` is audio time ``t0 + f / 30`` s. Every time stored by the builder is in
seconds; ``songs`` rows use the audio clock, clip rows are relative to the clip's first frame
except ``start`` (audio clock).

Motion is in the canonical world of :mod:`justlmd.lmd_dataset.core.easymocap`: SMPL y-up, metres,
right-handed, ground levelled at y = 0, ``trans`` = world position of the pelvis (joint 0).

Configs:

- ``songs``: one row per song (full motion, full-track audio by path, all lyric lines).
- ``clips``: fixed windows of ``clip_frames`` (default 150 = 5 s) every ``stride_frames``
  (default 15 = 0.5 s) with the matching audio excerpt, 35-d music features, the window's
  lyrics and a per-frame active-line index.

  The excerpt is stored as the bytes of a 16-bit PCM WAV at the track's own rate and channels
  (``{"bytes", "path": "<song>_<frame>.wav"}``): it needs no encoder at build time, is embedded
  in the Parquet export as is, and decodes with torchcodec (``row["audio"].get_all_samples()``
  or ``row["audio"]["array"]``). Music features are computed once per song on the full track
  and sliced (see ``_SongAudio.music``), as the pipeline computes them at inference.
- ``sliced``: the release's 6 s lyric-anchored groups of ``sliced.json`` (one row per group
  whose start lies inside the motion, clipped to the motion's end).

Use::

    from justlmd.lmd_dataset.hub.builder import JustLMD
    b = JustLMD(config_name="clips", data_dir="/data/JustLMD", stride_frames=30)
    b.download_and_prepare()
    ds = b.as_dataset()            # DatasetDict: train / validation / test (empty ones omitted)

or :func:`build_dataset`. The builder's ``datasets`` cache is keyed by the config, ``data_dir`` and
:func:`cache_fingerprint` (the raw files' names, sizes and mtimes and the feature code), so an
edited raw folder is rebuilt; ``download_mode="force_redownload"`` forces a rebuild.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import datasets
import numpy as np

from ..core.skeleton import WINDOW_FRAMES

logger = logging.getLogger(__name__)

__all__ = [
    "AUDIO_FILE",
    "LYRICS_FILE",
    "SLICED_FILE",
    "MOTION_FILE",
    "MOTION_SUBDIR",
    "BadSongError",
    "JustLMDConfig",
    "JustLMD",
    "SongSource",
    "LoadedSong",
    "find_songs",
    "load_song",
    "is_validation_song",
    "assign_split",
    "build_dataset",
    "cache_fingerprint",
    "songs_features",
    "clips_features",
    "sliced_features",
]

AUDIO_FILE = "audio.wav"
LYRICS_FILE = "lyrics.lrc"
SLICED_FILE = "sliced.json"
MOTION_FILE = "smplfull.json"
MOTION_SUBDIR = "output-smpl-3d"
GROUP_PREFIX = "Songs_"
TEST_GROUP = "Test"
SYNTH_GROUP = "Synth"
SYNTH_SIDECAR = "synth.json"  # LMD-Synth's ground truth; only its presence is looked at

DEFAULT_CLIP_FRAMES = WINDOW_FRAMES  # 5 s at 30 fps (EDGE)
DEFAULT_STRIDE_FRAMES = 15  # 0.5 s (EDGE)
DEFAULT_SLICED_SECONDS = 6.0  # the release's lyric-group window
DEFAULT_VALIDATION_FRACTION = 0.1
# The audio may end inside the last motion frame's 1/30 s (frame rounding when the release cut
# the tracks); up to half a frame short is accepted and the excerpt is padded with silence.
AUDIO_SHORTFALL_FRAMES = 0.5

SPLIT_ORDER = ("train", "validation", "test")


class BadSongError(ValueError):
    """A raw song folder that cannot be built; the message names the song and the file.

    Attributes: ``song`` (the song id), ``file`` (the offending path), ``problem`` (the detail).
    """

    def __init__(self, song: str, file: str | Path, problem: str):
        self.song = str(song)
        self.file = Path(file)
        self.problem = problem
        # The loaders' messages often start with the path already ("<path>: frame 000007 ...",
        # "<path>, line 6: ..."): name it once.
        rest = problem[len(str(file)) :] if problem.startswith(str(file)) else f": {problem}"
        super().__init__(f"song '{song}': {self.file}{rest}")


# ----------------------------------------------------------------------------------------------
# Features


def _line_feature() -> dict:
    return {
        "text": datasets.Value("string"),
        "start": datasets.Value("float64"),
        "end": datasets.Value("float64"),
    }


def songs_features() -> datasets.Features:
    """Features of the ``songs`` config (one row per song)."""
    return datasets.Features(
        {
            "id": datasets.Value("string"),
            "group": datasets.Value("string"),
            "synthetic": datasets.Value("bool"),
            "has_audio": datasets.Value("bool"),
            "fps": datasets.Value("float32"),
            "num_frames": datasets.Value("int32"),
            "betas": datasets.List(datasets.Value("float32"), length=10),
            "poses": datasets.Array2D(shape=(None, 72), dtype="float32"),
            "trans": datasets.Array2D(shape=(None, 3), dtype="float32"),
            "motion": datasets.Array2D(shape=(None, 151), dtype="float32"),
            "audio": datasets.Audio(),
            "audio_duration": datasets.Value("float64"),
            "motion_offset": datasets.Value("float64"),
            "lyrics": datasets.List(_line_feature()),
            "words": datasets.List(_line_feature()),
        }
    )


def _window_features(frames: int | None, clip_audio: bool, music_dim: int = 35) -> dict:
    feats: dict[str, Any] = {
        "song_id": datasets.Value("string"),
        "group": datasets.Value("string"),
        "synthetic": datasets.Value("bool"),
        "has_audio": datasets.Value("bool"),
        "start": datasets.Value("float64"),
        "start_frame": datasets.Value("int32"),
        "num_frames": datasets.Value("int32"),
        "motion": datasets.Array2D(shape=(frames, 151), dtype="float32"),
        "music": datasets.Array2D(shape=(frames, music_dim), dtype="float32"),
    }
    if clip_audio:
        feats["audio"] = datasets.Audio()
    feats["lyrics"] = datasets.List(_line_feature())
    feats["words"] = datasets.List(_line_feature())
    feats["line_index"] = datasets.List(datasets.Value("int32"), length=-1 if frames is None else frames)
    return feats


def clips_features(
    clip_frames: int = DEFAULT_CLIP_FRAMES, clip_audio: bool = True, music_dim: int = 35
) -> datasets.Features:
    """Features of the ``clips`` config (fixed ``clip_frames`` windows; ``music_dim`` = the
    width of the music recipe, 35 for ``edge35``)."""
    return datasets.Features(_window_features(clip_frames, clip_audio, music_dim))


def sliced_features(clip_audio: bool = True, music_dim: int = 35) -> datasets.Features:
    """Features of the ``sliced`` config (the release's lyric groups; variable length)."""
    feats = _window_features(None, clip_audio, music_dim)
    out: dict[str, Any] = {}
    for k, v in feats.items():
        out[k] = v
        if k == "start_frame":
            out["key"] = datasets.Value("string")
            out["text"] = datasets.Value("string")
    return datasets.Features(out)


# ----------------------------------------------------------------------------------------------
# Raw layout


@dataclass
class SongSource:
    """Where one song's files are. ``sliced`` is None when the folder has no ``sliced.json``,
    ``audio`` None when it has no ``audio.wav`` (the public release)."""

    song_id: str
    group: str
    folder: Path
    audio: Path | None
    lyrics: Path
    motion: Path
    sliced: Path | None
    synthetic: bool


def _group_name(folder: Path) -> str:
    return folder.name[len(GROUP_PREFIX) :] if folder.name.startswith(GROUP_PREFIX) else folder.name


def find_songs(
    data_dir: str | Path, require_sliced: bool = False, require_audio: bool = False
) -> tuple[list[SongSource], list[BadSongError]]:
    """Scan ``data_dir/Songs_*/<song>/`` (sorted by group, then song id).

    Returns ``(songs, problems)``: ``problems`` lists the folders that miss a required file
    (``lyrics.lrc``, ``smplfull.json`` at the root or under ``output-smpl-3d/``, ``audio.wav``
    when ``require_audio`` and ``sliced.json`` when ``require_sliced``). The caller raises or
    skips them. A song without ``audio.wav`` (allowed by default) has ``audio = None``.

    Raises:
        FileNotFoundError: ``data_dir`` is not a folder. ValueError: no ``Songs_*`` folder with a
        song in it, or the same song id in two groups.
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"raw JustLMD folder not found: {root}")
    groups = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(GROUP_PREFIX))
    songs: list[SongSource] = []
    problems: list[BadSongError] = []
    seen: dict[str, Path] = {}
    for gdir in groups:
        group = _group_name(gdir)
        for folder in sorted(p for p in gdir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            song_id = folder.name
            if song_id in seen:
                raise ValueError(
                    f"song id '{song_id}' appears twice: {seen[song_id]} and {folder}; song ids must be unique"
                )
            seen[song_id] = folder
            motion = folder / MOTION_FILE
            if not motion.is_file() and (folder / MOTION_SUBDIR / MOTION_FILE).is_file():
                motion = folder / MOTION_SUBDIR / MOTION_FILE
            sliced = folder / SLICED_FILE
            audio = folder / AUDIO_FILE
            required = (
                [audio, folder / LYRICS_FILE, motion] if require_audio else [folder / LYRICS_FILE, motion]
            )
            if require_sliced:
                required.append(sliced)
            missing = [p for p in required if not p.is_file()]
            if missing:
                where = missing[0]
                extra = f" (nor {MOTION_SUBDIR}/{MOTION_FILE})" if where == folder / MOTION_FILE else ""
                problems.append(BadSongError(song_id, where, f"file missing{extra}"))
                continue
            synthetic = group.lower().startswith(SYNTH_GROUP.lower()) or (folder / SYNTH_SIDECAR).is_file()
            songs.append(
                SongSource(
                    song_id=song_id,
                    group=group,
                    folder=folder,
                    audio=audio if audio.is_file() else None,
                    lyrics=folder / LYRICS_FILE,
                    motion=motion,
                    sliced=sliced if sliced.is_file() else None,
                    synthetic=synthetic,
                )
            )
    if not songs and not problems:
        hint = f" (pass its parent, {root.parent}, as data_dir)" if root.name.startswith(GROUP_PREFIX) else ""
        raise ValueError(
            f"{root}: no song folders found; expected {GROUP_PREFIX}<group>/<song>/ with {LYRICS_FILE}, "
            f"{MOTION_FILE} and (optionally) {AUDIO_FILE}{hint}"
        )
    return songs, problems


def is_validation_song(song_id: str, fraction: float) -> bool:
    """The deterministic validation rule: the first 8 bytes of SHA-256(song id), read as a
    fraction of 2**64, fall below ``fraction``. Stable across machines, Python versions and
    additions of other songs (each song's split depends on its own id only)."""
    digest = hashlib.sha256(song_id.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64 < fraction


def assign_split(
    source: SongSource,
    validation_fraction: float = DEFAULT_VALIDATION_FRACTION,
    validation_songs: Sequence[str] | None = None,
) -> str:
    """``"test"`` for ``Songs_Test``; ``"validation"`` for the ids in ``validation_songs`` (when
    given) or else by :func:`is_validation_song`; ``"train"`` otherwise."""
    if source.group.lower() == TEST_GROUP.lower():
        return "test"
    if validation_songs is not None:
        return "validation" if source.song_id in set(validation_songs) else "train"
    return "validation" if is_validation_song(source.song_id, validation_fraction) else "train"


# ----------------------------------------------------------------------------------------------
# Loading one song


@dataclass
class LoadedSong:
    """A validated song, ready to be turned into rows.

    Attributes:
        source: its files.
        motion: canonical :class:`~justlmd.lmd_dataset.core.motion.Motion` (y-up world, 30 fps).
        features: (T, 151) float32 motion features.
        lines: lyric lines sorted by start, seconds on the audio clock (ends clipped to the audio).
        motion_offset: ``t0``, seconds of audio at motion frame 0 (the first LRC timestamp).
        audio_sr, audio_frames, audio_channels: the audio file's rate (Hz), length (samples)
            and channel count; all None for a song without audio.
    """

    source: SongSource
    motion: Any
    features: np.ndarray
    lines: list
    motion_offset: float
    audio_sr: int | None
    audio_frames: int | None
    audio_channels: int | None

    @property
    def has_audio(self) -> bool:
        return self.audio_sr is not None

    @property
    def audio_duration(self) -> float | None:
        """Seconds of audio, None without audio."""
        return None if self.audio_sr is None else self.audio_frames / self.audio_sr

    @property
    def num_frames(self) -> int:
        return int(self.motion.num_frames)

    @property
    def fps(self) -> float:
        return float(self.motion.fps)


def _audio_info(source: SongSource) -> tuple[int, int, int]:
    """(sample rate, number of samples, channels) without decoding when libsndfile can read it."""
    try:
        import soundfile

        info = soundfile.info(str(source.audio))
        if info.frames > 0 and info.samplerate > 0:
            return int(info.samplerate), int(info.frames), int(info.channels)
    except Exception:  # libsndfile's own error types; fall back to a full decode below
        pass
    from ..core.music import load_audio

    try:
        y, sr = load_audio(source.audio, mono=False)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise BadSongError(source.song_id, source.audio, str(exc)) from exc
    return int(sr), int(y.shape[-1]), int(y.shape[0])


def load_song(source: SongSource) -> LoadedSong:
    """Read and validate one song's motion, lyrics and audio header (when it has audio).

    Raises:
        BadSongError: naming the song and file, for a frame gap / NaN / malformed field in
        ``smplfull.json`` (the frame is named), malformed lyrics or a line at or beyond the
        audio's end (the line is named), an undecodable audio file, or audio that ends before
        the motion does. Without audio only the motion and the lyrics are checked.
    """
    from ..core.easymocap import load_smplfull
    from ..core.lyrics import read_lyrics
    from ..core.motion import smplfit_to_motion

    if source.audio is not None:
        sr, n_samples, channels = _audio_info(source)
        duration: float | None = n_samples / sr
    else:
        sr = n_samples = channels = None
        duration = None
    try:
        lines = read_lyrics(source.lyrics, duration=duration)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise BadSongError(source.song_id, source.lyrics, str(exc)) from exc
    if not lines:
        raise BadSongError(
            source.song_id, source.lyrics, "no timed lyric line (motion frame 0 is the first LRC timestamp)"
        )
    t0 = float(lines[0].start)
    try:
        fit = load_smplfull(source.motion)
        motion = smplfit_to_motion(fit)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise BadSongError(source.song_id, source.motion, str(exc)) from exc
    needed = t0 + motion.num_frames / motion.fps
    if duration is not None and duration < needed - AUDIO_SHORTFALL_FRAMES / motion.fps:
        raise BadSongError(
            source.song_id,
            source.audio,
            f"audio is shorter than the motion: it lasts {duration:.3f} s but the motion's "
            f"{motion.num_frames} frames at {motion.fps:g} fps starting at the first lyric stamp "
            f"{t0:.3f} s need {needed:.3f} s",
        )
    return LoadedSong(
        source=source,
        motion=motion,
        features=np.ascontiguousarray(motion.features(), dtype=np.float32),
        lines=lines,
        motion_offset=t0,
        audio_sr=sr,
        audio_frames=n_samples,
        audio_channels=channels,
    )


def read_sliced(source: SongSource) -> list[tuple[str, float, str]]:
    """``sliced.json`` -> ``[(key "mm:ss.xxx", seconds, text)]`` in file order.

    Raises BadSongError naming the file for invalid JSON, a non-timestamp key or a non-string text.
    """
    from ..core.lyrics import parse_timestamp

    path = source.sliced if source.sliced is not None else source.folder / SLICED_FILE
    if not path.is_file():
        raise BadSongError(source.song_id, path, "file missing (the 'sliced' config needs it)")
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadSongError(source.song_id, path, f"not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise BadSongError(source.song_id, path, 'expected a JSON object {"mm:ss.xxx": "text", ...}')
    out = []
    for key, text in data.items():
        try:
            t = parse_timestamp(key)
        except ValueError as exc:
            raise BadSongError(source.song_id, path, f"key {key!r}: {exc}") from exc
        if not isinstance(text, str):
            raise BadSongError(
                source.song_id, path, f"key {key!r}: expected a string, got {type(text).__name__}"
            )
        out.append((key, t, text))
    return out


class _SongAudio:
    """A song's audio, for the clips' excerpts and the music features."""

    def __init__(self, song: LoadedSong, recipe: str = "edge35"):
        from ..core.music import load_audio

        self.recipe = recipe
        try:
            y, sr = load_audio(song.source.audio, mono=False)
        except (ValueError, FileNotFoundError, OSError) as exc:
            raise BadSongError(song.source.song_id, song.source.audio, str(exc)) from exc
        self.sr = int(sr)
        self.fps = song.fps
        self.full = y
        first = int(round(song.motion_offset * self.sr))
        # The motion's span, padded with silence when the audio ends up to half a frame early.
        span = int(round(song.num_frames / self.fps * self.sr))
        seg = y[:, first : first + span]
        if seg.shape[1] < span:
            seg = np.pad(seg, ((0, 0), (0, span - seg.shape[1])))
        self.samples = np.ascontiguousarray(seg, dtype=np.float32)
        self.song = song

    def music(self) -> np.ndarray:
        """(T, 35) music features under the motion: computed once on the whole track, then sliced.

        The track's first ``t0 mod 1/30`` s are dropped first, so that music frame ``K =
        floor(t0 * 30)`` is centred exactly on motion frame 0 (librosa's frame f is centred at
        f / 30 s); indexing the untrimmed track's features would be off by up to half a frame.
        """
        from ..core.music import music_features_at

        try:
            return music_features_at(
                self.full, self.sr, self.song.motion_offset, self.song.num_frames, recipe=self.recipe
            )
        except ValueError as exc:
            raise BadSongError(self.song.source.song_id, self.song.source.audio, str(exc)) from exc

    def excerpt_wav(self, start_frame: int, num_frames: int) -> bytes:
        """16-bit PCM WAV bytes of frames [start_frame, start_frame + num_frames), native rate and channels."""
        import soundfile

        a = int(round(start_frame / self.fps * self.sr))
        n = int(round(num_frames / self.fps * self.sr))
        seg = self.samples[:, a : a + n]
        buf = io.BytesIO()
        soundfile.write(buf, np.clip(seg.T, -1.0, 1.0), self.sr, format="WAV", subtype="PCM_16")
        return buf.getvalue()


def _line_dicts(lines) -> list[dict]:
    return [{"text": ln.text, "start": float(ln.start), "end": float(ln.end)} for ln in lines]


def _word_dicts(lines) -> list[dict]:
    return [
        {"text": w.text, "start": float(w.start), "end": float(w.end)}
        for ln in lines
        for w in (ln.words or ())
    ]


def song_row(song: LoadedSong) -> dict[str, Any]:
    """The ``songs`` row of a loaded song (audio by absolute path)."""
    m = song.motion
    betas = m.betas if m.betas is not None else np.zeros(10, np.float32)
    return {
        "id": song.source.song_id,
        "group": song.source.group,
        "synthetic": song.source.synthetic,
        "has_audio": song.has_audio,
        "fps": song.fps,
        "num_frames": song.num_frames,
        "betas": np.asarray(betas, np.float32).reshape(10),
        "poses": m.poses.astype(np.float32),
        "trans": m.trans.astype(np.float32),
        "motion": song.features,
        "audio": str(song.source.audio.resolve()) if song.has_audio else None,
        "audio_duration": song.audio_duration,
        "motion_offset": song.motion_offset,
        "lyrics": _line_dicts(song.lines),
        "words": _word_dicts(song.lines),
    }


def window_row(
    song: LoadedSong,
    audio: _SongAudio | None,
    music: np.ndarray | None,
    start_frame: int,
    num_frames: int,
    with_audio: bool,
) -> dict[str, Any]:
    """A clip row: frames [start_frame, start_frame + num_frames) of the song. ``audio`` and
    ``music`` are None for a song without audio: the row's ``audio`` and ``music`` are then None."""
    from ..core.lyrics import frame_line_index, window_lines

    fps = song.fps
    start = song.motion_offset + start_frame / fps
    lines = window_lines(song.lines, start, start + num_frames / fps)
    row: dict[str, Any] = {
        "song_id": song.source.song_id,
        "group": song.source.group,
        "synthetic": song.source.synthetic,
        "has_audio": audio is not None,
        "start": start,
        "start_frame": int(start_frame),
        "num_frames": int(num_frames),
        "motion": song.features[start_frame : start_frame + num_frames],
        "music": None if music is None else music[start_frame : start_frame + num_frames],
    }
    if with_audio:
        row["audio"] = (
            None
            if audio is None
            else {
                "bytes": audio.excerpt_wav(start_frame, num_frames),
                "path": f"{song.source.song_id}_{start_frame:06d}.wav",
            }
        )
    row["lyrics"] = _line_dicts(lines)
    row["words"] = _word_dicts(lines)
    row["line_index"] = frame_line_index(lines, num_frames, fps=fps, t0=0.0).astype(np.int32)
    return row


def clip_starts(num_frames: int, clip_frames: int, stride_frames: int) -> list[int]:
    """First frames of the full windows: 0, stride, 2 stride, ... while the window fits."""
    return list(range(0, num_frames - clip_frames + 1, stride_frames))


# ----------------------------------------------------------------------------------------------
# The builder


@dataclass
class JustLMDConfig(datasets.BuilderConfig):
    """Config of :class:`JustLMD`. ``name`` is ``songs``, ``clips`` or ``sliced``.

    Attributes:
        clip_frames: ``clips`` window length in frames (30 fps; default 150 = 5 s).
        stride_frames: ``clips`` hop between windows in frames (default 15 = 0.5 s).
        sliced_seconds: ``sliced`` window length in seconds (the release: 6).
        validation_fraction: share of non-test songs put in validation by the hash rule
            (:func:`is_validation_song`); 0 disables validation.
        validation_songs: explicit validation song ids (overrides ``validation_fraction``).
        skip_bad_songs: log a warning and skip a bad song folder instead of raising.
        require_audio: treat a song folder without ``audio.wav`` as bad (raise, or skip with
            ``skip_bad_songs``) instead of building it with ``audio = None`` and no music features.
        clip_audio: store the audio excerpt in ``clips`` / ``sliced`` rows.
        music_recipe: music features of ``clips`` / ``sliced`` rows (``justlmd.lmd_dataset.core.music``:
            ``edge35``, the default, or ``beat41``).
    """

    clip_frames: int = DEFAULT_CLIP_FRAMES
    stride_frames: int = DEFAULT_STRIDE_FRAMES
    sliced_seconds: float = DEFAULT_SLICED_SECONDS
    validation_fraction: float = DEFAULT_VALIDATION_FRACTION
    validation_songs: tuple[str, ...] | None = None
    skip_bad_songs: bool = False
    require_audio: bool = False
    clip_audio: bool = True
    music_recipe: str = "edge35"

    def check(self) -> None:
        """Validate the parameters (they may be set after construction by ``datasets``)."""
        if self.name not in ("songs", "clips", "sliced"):
            raise ValueError(f"unknown JustLMD config {self.name!r}: expected 'songs', 'clips' or 'sliced'")
        for attr in ("clip_frames", "stride_frames"):
            value = getattr(self, attr)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{attr} must be a positive whole number of frames, got {value!r}")
        if not (isinstance(self.sliced_seconds, int | float) and self.sliced_seconds > 0):
            raise ValueError(f"sliced_seconds must be > 0, got {self.sliced_seconds!r}")
        f = self.validation_fraction
        if not (isinstance(f, int | float) and 0.0 <= f < 1.0 and math.isfinite(f)):
            raise ValueError(f"validation_fraction must be in [0, 1), got {f!r}")
        from ..core.music import music_dim

        music_dim(self.music_recipe)  # ValueError naming the known recipes
        if self.validation_songs is not None:
            if isinstance(self.validation_songs, str):
                raise ValueError("validation_songs must be a list of song ids, not one string")
            self.validation_songs = tuple(str(s) for s in self.validation_songs)


class JustLMD(datasets.GeneratorBasedBuilder):
    """The JustLMD dataset (music, timed lyrics, SMPL dance) from its raw layout.

    See the module docstring for the layout, configs and timing; :func:`songs_features`,
    :func:`clips_features`, :func:`sliced_features` for the schemas.
    """

    BUILDER_CONFIG_CLASS = JustLMDConfig
    BUILDER_CONFIGS = [
        JustLMDConfig(
            name="songs", description="One row per song: full motion, full-track audio, timed lyrics."
        ),
        JustLMDConfig(
            name="clips",
            description="Fixed windows (default 150 frames = 5 s, stride 15) with audio, music features, lyrics.",
        ),
        JustLMDConfig(name="sliced", description="The release's 6 s lyric-anchored groups of sliced.json."),
    ]
    DEFAULT_CONFIG_NAME = "songs"
    # Rows hold whole songs or clips with audio bytes: keep Arrow batches small in memory.
    DEFAULT_WRITER_BATCH_SIZE = 16

    config: JustLMDConfig

    def __init__(self, *args, dataset_name: str | None = "justlmd", **kwargs):
        data_dir = kwargs.get("data_dir")
        if kwargs.get("hash") is None and data_dir and Path(data_dir).is_dir():
            # datasets keys its cache by config and data_dir only; this makes an edited raw folder
            # or a change to the feature code rebuild instead of returning stale rows.
            kwargs["hash"] = cache_fingerprint(data_dir)
        super().__init__(*args, dataset_name=dataset_name, **kwargs)
        #: (song id, reason) of the songs skipped by ``skip_bad_songs`` during the last build.
        self.skipped: list[tuple[str, str]] = []

    def _info(self) -> datasets.DatasetInfo:
        self.config.check()
        if self.config.name == "songs":
            features = songs_features()
        elif self.config.name == "clips":
            from ..core.music import music_dim

            features = clips_features(
                self.config.clip_frames, self.config.clip_audio, music_dim(self.config.music_recipe)
            )
        else:
            from ..core.music import music_dim

            features = sliced_features(self.config.clip_audio, music_dim(self.config.music_recipe))
        from .export import CITATION

        return datasets.DatasetInfo(
            description=self.config.description or "JustLMD",
            features=features,
            citation=CITATION,
            license="mit",
        )

    def _bad(self, err: BadSongError) -> None:
        if not self.config.skip_bad_songs:
            raise err
        logger.warning("skipping %s", err)
        self.skipped.append((err.song, str(err)))

    def _split_generators(self, dl_manager) -> list[datasets.SplitGenerator]:
        if not self.config.data_dir:
            raise ValueError(
                "JustLMD needs data_dir: the raw folder that holds Songs_*/<song>/ "
                "(e.g. JustLMD(config_name='songs', data_dir='/data/JustLMD'))"
            )
        self.skipped = []
        root = Path(self.config.data_dir).expanduser().resolve()
        songs, problems = find_songs(
            root, require_sliced=self.config.name == "sliced", require_audio=self.config.require_audio
        )
        for err in problems:
            self._bad(err)
        if not songs:
            raise ValueError(f"{root}: no usable song folder (all {len(problems)} skipped as bad)")
        if self.config.validation_songs is not None:
            known = {s.song_id: s for s in songs} | {p.song: None for p in problems}
            unknown = [s for s in self.config.validation_songs if s not in known]
            if unknown:
                raise ValueError(f"validation_songs not found under {root}: {', '.join(unknown)}")
            test = [s for s in self.config.validation_songs if known[s] and assign_split(known[s]) == "test"]
            if test:
                raise ValueError(f"validation_songs are test songs ({TEST_GROUP} group): {', '.join(test)}")
        by_split: dict[str, list[SongSource]] = {k: [] for k in SPLIT_ORDER}
        for s in songs:
            split = assign_split(s, self.config.validation_fraction, self.config.validation_songs)
            by_split[split].append(s)
        return [
            datasets.SplitGenerator(name=name, gen_kwargs={"songs": by_split[name], "split": name})
            for name in SPLIT_ORDER
            if by_split[name]
        ]

    def _download_and_prepare(self, dl_manager, verification_mode, **prepare_split_kwargs):
        try:
            super()._download_and_prepare(dl_manager, verification_mode, **prepare_split_kwargs)
        except datasets.exceptions.DatasetGenerationError as exc:
            # datasets wraps every generator error in a generic message; the user needs ours,
            # which names the song and the file.
            if isinstance(exc.__cause__, BadSongError):
                raise exc.__cause__ from None
            raise

    def as_dataset(self, split=None, **kwargs):
        """As ``datasets``' ``as_dataset``, leaving out splits whose songs were all skipped as bad
        (``datasets`` cannot open an empty split)."""
        if split is None and self.info.splits:
            nonempty = [s for s, info in self.info.splits.items() if info.num_examples > 0]
            if not nonempty:
                raise ValueError(
                    f"no song could be built from {self.config.data_dir}: all were skipped as bad "
                    f"({'; '.join(reason for _, reason in self.skipped) or 'see the warnings'})"
                )
            if len(nonempty) < len(self.info.splits):
                base = super().as_dataset  # zero-argument super() does not work inside a comprehension
                return datasets.DatasetDict({s: base(split=s, **kwargs) for s in nonempty})
        return super().as_dataset(split=split, **kwargs)

    def _generate_examples(self, songs: list[SongSource], split: str) -> Iterator[tuple[str, dict[str, Any]]]:
        from datasets.utils.tqdm import tqdm

        cfg = self.config
        for source in tqdm(songs, desc=f"JustLMD {cfg.name} ({split})", unit="song", leave=False):
            try:
                rows = list(self._song_rows(source))
            except BadSongError as err:
                self._bad(err)
                continue
            yield from rows

    def _song_rows(self, source: SongSource) -> Iterator[tuple[str, dict[str, Any]]]:
        """All rows of one song, computed before any is yielded so a bad song yields nothing."""
        cfg = self.config
        sliced = read_sliced(source) if cfg.name == "sliced" else None
        song = load_song(source)
        if cfg.name == "songs":
            yield source.song_id, song_row(song)
            return
        if song.has_audio:
            audio: _SongAudio | None = _SongAudio(song, self.config.music_recipe)
            music = audio.music()
        else:
            audio, music = None, None  # rows with audio = None, music = None
        if cfg.name == "clips":
            starts = clip_starts(song.num_frames, cfg.clip_frames, cfg.stride_frames)
            if not starts:
                logger.warning(
                    "song '%s' has %d frames, fewer than one %d-frame clip: no clips",
                    source.song_id,
                    song.num_frames,
                    cfg.clip_frames,
                )
            for f in starts:
                yield (
                    f"{source.song_id}/{f:06d}",
                    window_row(song, audio, music, f, cfg.clip_frames, cfg.clip_audio),
                )
            return
        window = int(round(cfg.sliced_seconds * song.fps))
        for key, t, text in sliced or []:
            f = int(round((t - song.motion_offset) * song.fps))
            if f < 0 or f >= song.num_frames:
                continue  # the group starts before or after the motion
            n = min(window, song.num_frames - f)
            row = window_row(song, audio, music, f, n, cfg.clip_audio)
            row["key"] = key
            row["text"] = text
            yield f"{source.song_id}/{key}", row


# The modules whose code decides the rows: a change to any of them invalidates cached builds.
_CODE_MODULES = (
    "hub/builder.py",
    "core/easymocap.py",
    "core/motion.py",
    "core/rotations.py",
    "core/kinematics.py",
    "core/skeleton.py",
    "core/lyrics.py",
    "core/music.py",
)


def cache_fingerprint(data_dir: str | Path) -> str:
    """16 hex digits of SHA-256 over the raw song files' names, sizes and modification times,
    each song's audio presence (so adding an ``audio.wav`` later rebuilds its rows with audio and
    music features) and the source of the modules that compute the rows. Stat calls only: no
    file is read."""
    h = hashlib.sha256()
    root = Path(data_dir)
    for group in sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(GROUP_PREFIX)):
        for folder in sorted(p for p in group.iterdir() if p.is_dir()):
            has_audio = (folder / AUDIO_FILE).is_file()
            h.update(f"{folder.relative_to(root).as_posix()}|audio={int(has_audio)}\n".encode())
        for path in sorted(group.rglob("*")):
            if path.is_file():
                st = path.stat()
                h.update(f"{path.relative_to(root).as_posix()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    here = Path(__file__).resolve().parents[1]  # lmd_dataset/
    for name in _CODE_MODULES:
        f = here / name
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def build_dataset(
    data_dir: str | Path,
    config_name: str = "songs",
    cache_dir: str | Path | None = None,
    force: bool = False,
    **config_kwargs,
) -> datasets.DatasetDict:
    """Build (or reuse from the cache) a config and return its :class:`datasets.DatasetDict`.

    ``config_kwargs`` are :class:`JustLMDConfig` fields (``clip_frames=90``, ...). ``force``
    regenerates even when the cache holds this config for this ``data_dir``.
    """
    builder = JustLMD(
        config_name=config_name,
        data_dir=str(Path(data_dir).expanduser().resolve()),
        cache_dir=None if cache_dir is None else str(cache_dir),
        **config_kwargs,
    )
    builder.download_and_prepare(download_mode="force_redownload" if force else None)
    return builder.as_dataset()
