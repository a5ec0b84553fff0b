"""LMD-Synth on real recordings: beats, bars, sections and loudness estimated from the audio.

:func:`analyse_recording` reads a recording (wav/ogg/mp3/flac, any length, mono or stereo) and
estimates, all on the audio's clock in seconds:

* **beats and downbeats** with the beat tracker of the music features
  (:func:`justlmd.lmd_dataset.core.music.estimate_beat_grid`, so the dancer moves on exactly the beats the
  model's ``beat41`` features mark), 4/4 assumed; the grid starts at the first downbeat;
* **sections** by novelty on a bar-synchronous self-similarity matrix of MFCC + chroma
  (checkerboard kernel of 4 bars, boundaries at novelty peaks at least 4 bars apart), each
  section then labelled by clustering: the most repeated material is the "chorus", the second
  the "verse", the rest "bridge", with a short first section as "intro" and a short last one
  as "outro";
* **energy**: the loudness (RMS, dB) around each beat, mapped to 0..1 between the song's 5th
  and 95th percentiles.

:func:`plan_from_recording` turns that into a :class:`~justlmd.lmd_dataset.synth.music.SongPlan` with
``source="recording"`` and the estimated ``beat_grid`` / ``energy``, which the lyric writer
and the choreographer use like a MIDI plan. Recordings with no usable pulse (fewer than 16
beats, or beat intervals too irregular) raise :class:`UnusableRecording` with the reason.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .music import BEATS_PER_BAR, SAMPLE_RATE, Section, SongPlan

AUDIO_EXTENSIONS = (".wav", ".ogg", ".oga", ".mp3", ".flac")
MIN_BEATS = 16
MAX_INTERVAL_CV = 0.2  # beat-interval coefficient of variation above which there is no pulse
MIN_SECTION_BARS = 4
SILENCE_RMS = 1e-4  # about -80 dBFS


class UnusableRecording(ValueError):
    """A recording that cannot be danced to; ``reason`` says why (the message names the file)."""

    def __init__(self, path: str | os.PathLike, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = str(path)
        self.reason = reason


@dataclass
class RecordingAnalysis:
    """What :func:`analyse_recording` found (seconds on the audio clock).

    Attributes:
        path: the recording; duration: its length (s); sample_rate: its native rate (Hz).
        beats: ``(B,)`` beat times from the first downbeat on; downbeats: ``(M,)`` bar starts.
        tempo: median BPM; interval_cv: coefficient of variation of the beat intervals.
        sections: ``(name, start_bar, num_bars)`` covering the bars in order.
        energy: ``(B,)`` loudness per beat, 0..1.
    """

    path: str
    duration: float
    sample_rate: int
    beats: np.ndarray
    downbeats: np.ndarray
    tempo: float
    interval_cv: float
    sections: list[tuple[str, int, int]]
    energy: np.ndarray

    @property
    def num_bars(self) -> int:
        return (len(self.beats) - 1) // BEATS_PER_BAR


def find_recordings(folder: str | os.PathLike) -> list[Path]:
    """Audio files (wav/ogg/oga/mp3/flac) under ``folder``, recursively, sorted by path.

    Raises FileNotFoundError when the folder does not exist, ValueError when it holds none.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FileNotFoundError(f"--music folder not found: {root}")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in AUDIO_EXTENSIONS and p.is_file())
    if not files:
        raise ValueError(f"{root}: no recordings found (looked for {', '.join(AUDIO_EXTENSIONS)})")
    return files


def _novelty_boundaries(feats: np.ndarray, min_gap: int) -> list[int]:
    """Bar indices where a new section starts (besides 0), from a checkerboard-kernel novelty
    curve on the cosine self-similarity of bar-synchronous features ``(num_bars, D)``."""
    n = feats.shape[0]
    if n < 2 * min_gap:
        return []
    x = feats - feats.mean(axis=0, keepdims=True)
    x = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-9)
    ssm = x @ x.T
    h = min_gap
    sign = np.ones((2 * h, 2 * h))
    sign[:h, h:] = -1
    sign[h:, :h] = -1
    pad = np.pad(ssm, h, mode="edge")
    nov = np.array([float(np.sum(pad[i : i + 2 * h, i : i + 2 * h] * sign)) for i in range(n)])
    nov[:min_gap] = -np.inf
    nov[n - min_gap + 1 :] = -np.inf
    picked: list[int] = []
    # Greedy peak picking, strongest first, at least min_gap bars apart and above the median.
    finite = nov[np.isfinite(nov)]
    thresh = float(np.median(finite)) if finite.size else 0.0
    for i in np.argsort(-nov):
        if not np.isfinite(nov[i]) or nov[i] <= thresh:
            break
        if all(abs(int(i) - j) >= min_gap for j in picked):
            picked.append(int(i))
    return sorted(picked)


def _label_sections(feats: np.ndarray, bounds: list[int]) -> list[tuple[str, int, int]]:
    """Name the segments ``[bounds[i], bounds[i+1])`` by how often their material repeats."""
    segs = [(a, b - a) for a, b in zip(bounds[:-1], bounds[1:])]
    means = np.stack([feats[a : a + n].mean(axis=0) for a, n in segs])
    means = means - feats.mean(axis=0, keepdims=True)
    means = means / np.maximum(np.linalg.norm(means, axis=1, keepdims=True), 1e-9)
    sim = means @ means.T
    # Cluster: a segment joins the first earlier segment it resembles (cosine > 0.6).
    cluster = list(range(len(segs)))
    for i in range(len(segs)):
        for j in range(i):
            if sim[i, j] > 0.6:
                cluster[i] = cluster[j]
                break
    counts: dict[int, int] = {}
    for c in cluster:
        counts[c] = counts.get(c, 0) + 1
    ranked = sorted(counts, key=lambda c: (-counts[c], cluster.index(c)))
    names = {}
    for r, c in enumerate(ranked):
        names[c] = "chorus" if r == 0 and counts[c] > 1 else ("verse" if r <= 1 else "bridge")
    out = [(names[c], a, n) for c, (a, n) in zip(cluster, segs)]
    if len(out) > 2 and out[0][2] <= MIN_SECTION_BARS:
        out[0] = ("intro", out[0][1], out[0][2])
    if len(out) > 2 and out[-1][2] <= MIN_SECTION_BARS:
        out[-1] = ("outro", out[-1][1], out[-1][2])
    if not any(name in ("verse", "chorus", "bridge") for name, _, _ in out):
        out = [("verse", a, n) for _, a, n in out]
    return out


def analyse_recording(path: str | os.PathLike, max_seconds: float | None = None) -> RecordingAnalysis:
    """Estimate beats, downbeats, sections and loudness of a recording (see the module docstring).

    Args:
        path: audio file (wav, ogg, mp3, flac; mono or stereo; any sample rate).
        max_seconds: analyse (and later dance) only the first this many seconds.

    Raises:
        FileNotFoundError; ValueError (undecodable, empty); :class:`UnusableRecording` (silent,
        too short, or no steady pulse) — each naming the file.
    """
    import librosa

    from ..core.music import HOP, MUSIC_SR, estimate_beat_grid, load_audio, prepare_audio

    y, sr = load_audio(path)
    if max_seconds is not None:
        y = y[: int(round(max_seconds * sr))]
    duration = y.shape[0] / sr
    if duration < 10.0:
        raise UnusableRecording(path, f"too short to dance to ({duration:.1f} s < 10 s)")
    if float(np.sqrt(np.mean(np.square(y, dtype=np.float64)))) < SILENCE_RMS:
        raise UnusableRecording(path, "silent (RMS below -80 dBFS)")
    grid = estimate_beat_grid(y, sr)
    bt = grid.beat_times()
    if bt.size < MIN_BEATS:
        raise UnusableRecording(path, f"no detectable tempo ({bt.size} beats found, need {MIN_BEATS})")
    intervals = np.diff(bt)
    cv = float(np.std(intervals) / max(float(np.mean(intervals)), 1e-9))
    if cv > MAX_INTERVAL_CV:
        raise UnusableRecording(
            path, f"no steady pulse (beat-interval variation {cv:.2f} > {MAX_INTERVAL_CV})"
        )
    beats = bt[grid.downbeat :]
    n_bars = (beats.size - 1) // BEATS_PER_BAR
    if n_bars < 2 * MIN_SECTION_BARS:
        raise UnusableRecording(path, f"too few bars ({n_bars}) after the first downbeat")
    beats = beats[: n_bars * BEATS_PER_BAR + 1]

    ym, _ = prepare_audio(y, sr)
    mfcc = librosa.feature.mfcc(y=ym, sr=MUSIC_SR, n_mfcc=13, hop_length=HOP)
    chroma = librosa.feature.chroma_stft(y=ym, sr=MUSIC_SR, hop_length=HOP)
    rms = librosa.feature.rms(y=ym, hop_length=HOP)[0]
    n = min(mfcc.shape[1], chroma.shape[1], rms.shape[0])
    frames = np.clip(np.round(beats * MUSIC_SR / HOP).astype(np.int64), 0, n - 1)
    bar_frames = frames[::BEATS_PER_BAR]
    feat = np.concatenate([mfcc[1:, :n] / 50.0, chroma[:, :n]], axis=0)
    bar_feats = librosa.util.sync(feat, bar_frames, aggregate=np.mean)[:, 1 : len(bar_frames)].T
    bounds = [0, *_novelty_boundaries(bar_feats, MIN_SECTION_BARS), n_bars]
    sections = _label_sections(bar_feats, bounds)

    db = librosa.amplitude_to_db(np.maximum(rms[:n], 1e-6), ref=1.0)
    half = max(1, int(round(0.5 * np.median(np.diff(frames)))))
    per_beat = np.array([float(np.mean(db[max(0, f - half) : f + half + 1])) for f in frames])
    lo, hi = np.percentile(per_beat, [5, 95])
    energy = np.clip((per_beat - lo) / max(hi - lo, 3.0), 0.0, 1.0)
    return RecordingAnalysis(
        path=str(path),
        duration=float(duration),
        sample_rate=int(sr),
        beats=beats,
        downbeats=beats[::BEATS_PER_BAR][:n_bars],
        tempo=float(60.0 / np.median(np.diff(beats))),
        interval_cv=cv,
        sections=sections,
        energy=energy,
    )


def plan_from_recording(analysis: RecordingAnalysis) -> SongPlan:
    """A :class:`SongPlan` on the recording's estimated grid (``source="recording"``).

    ``lead_in`` is the first downbeat; the arrangement fields that only MIDI songs use are
    set to ``"recording"`` / 0.
    """
    beats = np.asarray(analysis.beats, dtype=np.float64)
    n_bars = analysis.num_bars

    def bar_t(b: int) -> float:
        return float(beats[min(b * BEATS_PER_BAR, len(beats) - 1)])

    sections = [Section(name, a, n, bar_t(a), bar_t(a + n)) for name, a, n in analysis.sections]
    return SongPlan(
        tempo=float(analysis.tempo),
        lead_in=float(beats[0]),
        num_bars=n_bars,
        sections=sections,
        key=0,
        mode="major",
        groove="recording",
        bass_pattern="recording",
        chord_style="recording",
        programs={},
        progressions={},
        extra={"audio_seconds": float(analysis.duration), "recording": analysis.path},
        beat_grid=beats,
        energy=np.asarray(analysis.energy, dtype=np.float64),
        source="recording",
    )


def write_release_audio(
    src: str | os.PathLike, dst: str | os.PathLike, max_seconds: float | None = None
) -> float:
    """Write ``src`` as the release's ``audio.wav`` format (stereo, 18 kHz, 16-bit PCM) to
    ``dst`` (atomically); returns its duration in seconds. Mono recordings are duplicated to
    both channels."""
    import soundfile

    from ..core.io_utils import atomic_path
    from ..core.music import load_audio

    y, _ = load_audio(src, sr=SAMPLE_RATE, mono=False)
    if y.shape[0] == 1:
        y = np.repeat(y, 2, axis=0)
    elif y.shape[0] > 2:
        y = np.stack([y[0::2].mean(axis=0), y[1::2].mean(axis=0)])
    if max_seconds is not None:
        y = y[:, : int(round(max_seconds * SAMPLE_RATE))]
    peak = float(np.max(np.abs(y))) if y.size else 0.0
    if peak > 1.0:
        y = y / peak
    with atomic_path(Path(dst)) as tmp:
        soundfile.write(str(tmp), np.ascontiguousarray(y.T), SAMPLE_RATE, format="WAV", subtype="PCM_16")
    return y.shape[1] / SAMPLE_RATE


__all__ = [
    "AUDIO_EXTENSIONS",
    "RecordingAnalysis",
    "UnusableRecording",
    "analyse_recording",
    "find_recordings",
    "plan_from_recording",
    "write_release_audio",
]
