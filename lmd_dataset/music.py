"""Music I/O and the 35-d per-frame music features (EDGE's "baseline" recipe, librosa).

``music_features`` resamples to :data:`MUSIC_SR` = 30 × 512 = 15360 Hz mono and uses hop
:data:`HOP` = 512 samples, so one feature frame is exactly one 30 fps motion frame. Columns:

=============  =======  =========================================================
slice          width    content
=============  =======  =========================================================
ONSET_ENV      1        ``librosa.onset.onset_strength`` (spectral flux envelope)
MFCC           20       ``librosa.feature.mfcc(n_mfcc=20)``
CHROMA         12       ``librosa.feature.chroma_cens(n_chroma=12)``
ONSET_PEAK     1        one-hot of ``librosa.onset.onset_detect`` on the envelope
BEAT           1        one-hot of ``librosa.beat.beat_track`` on the envelope (tightness 100)
=============  =======  =========================================================

Frame ``f`` is centred at ``f / 30`` s (librosa's centred frames). librosa yields
``1 + n // 512`` frames for ``n`` resampled samples; the last one sits on the very end of the
track. We keep ``T = floor(duration * 30)`` frames — the frames whose 1/30 s interval
``[f/30, (f+1)/30)`` lies inside the audio — which is what a motion of the same duration has
(EDGE chops its 5 s clips to 150 frames the same way). ``num_frames=`` pads/crops to a motion.

Measured property of the recipe (tests/test_music.py): librosa's ``onset_strength(center=True)``
shifts the envelope by ``n_fft // (2 * hop)`` frames, which places a sharp onset about one frame
late; on a 120 BPM click track the onset peaks and beats trail the clicks by 0.17–1.17 frames
(0–33 ms late, never early) depending on where the click falls between frame centres. Kept as
is, because it is the recipe EDGE-style models and the BAS metric are built on.

Deviation from EDGE: when no ``start_bpm`` is given the beat tracker's starting tempo is
estimated from the same 15360 Hz onset envelope (EDGE reads it from AIST++ file names, or
estimates it from a 22050 Hz reload of the file).

``NUMBA_CACHE_DIR`` defaults to ``~/.cache/justlmd/numba`` (XDG aware) when unset; it only takes
effect if numba has not been imported before this module.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np


def _default_numba_cache() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "justlmd", "numba")


# librosa's numba kernels compile on first use (10–20 s); a writable cache keeps later runs warm
# even when site-packages is read-only. Must be set before numba is imported.
os.environ.setdefault("NUMBA_CACHE_DIR", _default_numba_cache())

__all__ = [
    "FPS",
    "MUSIC_SR",
    "HOP",
    "MUSIC_DIM",
    "ONSET_ENV",
    "MFCC",
    "CHROMA",
    "ONSET_PEAK",
    "BEAT",
    "load_audio",
    "music_features",
    "beat_frames",
    "num_music_frames",
]

FPS = 30
HOP = 512
MUSIC_SR = FPS * HOP  # 15360 Hz: one hop per 30 fps frame
MUSIC_DIM = 35
ONSET_ENV = slice(0, 1)
MFCC = slice(1, 21)
CHROMA = slice(21, 33)
ONSET_PEAK = slice(33, 34)
BEAT = slice(34, 35)

# Below this many samples at MUSIC_SR, chroma's constant-Q filters have nothing to work with.
_MIN_SAMPLES = 2048


def _check_samples(y: np.ndarray, source: str) -> None:
    if y.size == 0 or y.shape[-1] == 0:
        raise ValueError(f"{source}: audio is empty (0 samples)")
    if not np.all(np.isfinite(y)):
        bad = int(np.argmax(~np.isfinite(y.reshape(-1))))
        raise ValueError(f"{source}: audio contains NaN or infinite samples (first at flat index {bad})")


def load_audio(path: str | os.PathLike, sr: int | None = None, mono: bool = True) -> tuple[np.ndarray, int]:
    """Read an audio file as float32 in [-1, 1].

    soundfile (libsndfile: wav, flac, ogg, mp3 with recent libsndfile) is tried first, then
    librosa's audioread fallback for anything else ffmpeg can decode.

    Args:
        path: audio file.
        sr: resample to this rate (Hz); None keeps the file's rate.
        mono: average the channels.

    Returns:
        ``(audio, sr)``: ``audio`` is ``(N,)`` when mono, else ``(C, N)`` (librosa's layout).

    Raises:
        FileNotFoundError: no such file. ValueError: undecodable, empty, or NaN/inf samples —
        each message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"audio file not found: {path}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: audio file is empty (0 bytes)")
    errors: list[str] = []
    y: np.ndarray | None = None
    file_sr = 0
    try:
        import soundfile

        data, file_sr = soundfile.read(str(path), dtype="float32", always_2d=True)
        y = data.T  # (C, N)
    except Exception as exc:  # libsndfile raises its own error types for undecodable input
        errors.append(f"soundfile: {exc}")
    if y is None:
        try:
            import librosa

            with warnings.catch_warnings():
                # librosa warns "PySoundFile failed. Trying audioread instead." — that is the plan.
                warnings.simplefilter("ignore")
                data, file_sr = librosa.load(str(path), sr=None, mono=False)
            y = np.atleast_2d(np.asarray(data, dtype=np.float32))
        except Exception as exc:
            errors.append(f"audioread: {exc}")
    if y is None:
        raise ValueError(f"{path}: cannot decode audio ({'; '.join(errors)})")
    _check_samples(y, str(path))
    if mono:
        y = y.mean(axis=0)
    if sr is not None and int(sr) != int(file_sr):
        import librosa

        y = librosa.resample(y, orig_sr=int(file_sr), target_sr=int(sr), axis=-1)
        file_sr = int(sr)
    return np.ascontiguousarray(y, dtype=np.float32), int(file_sr)


def _to_mono(audio: np.ndarray, sr: int) -> np.ndarray:
    """(N,), (C, N) or (N, C) with C <= 8 -> mono float32 (N,). Validates."""
    y = np.asarray(audio)
    if not np.issubdtype(y.dtype, np.number) or np.iscomplexobj(y):
        raise ValueError(f"audio must be a real numeric array, got dtype {y.dtype}")
    y = y.astype(np.float32, copy=False)
    if y.ndim == 2:
        # Accept soundfile's (N, C) too: the channel axis is the short one.
        ch_axis = 0 if y.shape[0] <= y.shape[1] else 1
        if y.shape[ch_axis] > 8:
            raise ValueError(f"audio of shape {y.shape} is not (N,), (C, N) or (N, C) with C <= 8 channels")
        y = y.mean(axis=ch_axis)
    elif y.ndim != 1:
        raise ValueError(f"audio must be (N,) or (C, N), got shape {y.shape}")
    if not (isinstance(sr, (int, np.integer)) or float(sr).is_integer()) or sr <= 0:
        raise ValueError(f"sample rate must be a positive integer (Hz), got {sr!r}")
    _check_samples(y, "audio")
    return y


def _prepare(audio: np.ndarray, sr: int) -> tuple[np.ndarray, int]:
    """Mono at MUSIC_SR plus T = floor(duration * 30) computed on the original samples."""
    y = _to_mono(audio, sr)
    sr = int(sr)
    num_frames = num_music_frames(y.shape[0], sr)
    if sr != MUSIC_SR:
        import librosa

        y = librosa.resample(y, orig_sr=sr, target_sr=MUSIC_SR)
    if y.shape[0] < _MIN_SAMPLES:
        raise ValueError(
            f"audio is too short for music features: {y.shape[0] / MUSIC_SR:.3f} s "
            f"(need at least {_MIN_SAMPLES / MUSIC_SR:.3f} s)"
        )
    return y.astype(np.float32, copy=False), num_frames


def num_music_frames(num_samples: int, sr: int) -> int:
    """Frames :func:`music_features` returns for ``num_samples`` at ``sr``: ``floor(N * 30 / sr)``."""
    # The epsilon keeps an exact multiple (5 s at 44.1 kHz -> 150) from flooring to 149.
    return int(math.floor(num_samples * FPS / sr + 1e-9))


def _envelope(y: np.ndarray) -> np.ndarray:
    import librosa

    return librosa.onset.onset_strength(y=y, sr=MUSIC_SR, hop_length=HOP)


def _beats(envelope: np.ndarray, start_bpm: float | None, tightness: float) -> np.ndarray:
    import librosa

    if start_bpm is None:
        # EDGE estimates the starting tempo when it cannot read it from an AIST++ file name.
        start_bpm = float(
            np.atleast_1d(librosa.feature.tempo(onset_envelope=envelope, sr=MUSIC_SR, hop_length=HOP))[0]
        )
        if not math.isfinite(start_bpm) or start_bpm <= 0:
            start_bpm = 120.0
    _, beats = librosa.beat.beat_track(
        onset_envelope=envelope,
        sr=MUSIC_SR,
        hop_length=HOP,
        start_bpm=start_bpm,
        tightness=tightness,
        units="frames",
    )
    return np.asarray(beats, dtype=np.int64)


def music_features(
    audio: np.ndarray,
    sr: int,
    num_frames: int | None = None,
    start_bpm: float | None = None,
    tightness: float = 100.0,
) -> np.ndarray:
    """The 35-d EDGE baseline music features at 30 fps.

    Args:
        audio: waveform, ``(N,)`` or ``(C, N)`` / ``(N, C)`` (averaged to mono), any scale.
        sr: its sample rate in Hz (resampled to 15360 Hz).
        num_frames: crop or pad to this many frames (padding repeats the last frame's continuous
            features and leaves the one-hots at 0). Default ``floor(duration * 30)``.
        start_bpm: beat tracker's starting tempo; None estimates it from the onset envelope.
        tightness: beat tracker's tightness (EDGE uses 100).

    Returns:
        ``(T, 35)`` float32, columns per :data:`ONSET_ENV`, :data:`MFCC`, :data:`CHROMA`,
        :data:`ONSET_PEAK`, :data:`BEAT`; row ``f`` is centred at ``f / 30`` s.

    Raises:
        ValueError: empty, NaN/inf, too short (< 0.13 s), or badly shaped audio.
    """
    import librosa

    y, total = _prepare(audio, sr)
    envelope = _envelope(y)
    mfcc = librosa.feature.mfcc(y=y, sr=MUSIC_SR, n_mfcc=20, hop_length=HOP)
    with warnings.catch_warnings():
        # Short clips and silence make the CQT's low octaves warn (n_fft > signal, no pitch to
        # tune on); the result is still defined (finite), so these are noise here.
        warnings.filterwarnings("ignore", message=r"n_fft=\d+ is too large", category=UserWarning)
        warnings.filterwarnings("ignore", message="Trying to estimate tuning", category=UserWarning)
        chroma = librosa.feature.chroma_cens(y=y, sr=MUSIC_SR, hop_length=HOP, n_chroma=12)
    n = min(envelope.shape[0], mfcc.shape[1], chroma.shape[1])
    peaks = librosa.onset.onset_detect(onset_envelope=envelope, sr=MUSIC_SR, hop_length=HOP, units="frames")
    peak_onehot = np.zeros(n, dtype=np.float32)
    peak_onehot[peaks[peaks < n]] = 1.0
    beats = _beats(envelope, start_bpm, tightness)
    beat_onehot = np.zeros(n, dtype=np.float32)
    beat_onehot[beats[beats < n]] = 1.0
    feats = np.concatenate(
        [envelope[:n, None], mfcc[:, :n].T, chroma[:, :n].T, peak_onehot[:, None], beat_onehot[:, None]],
        axis=1,
    ).astype(np.float32)
    target = total if num_frames is None else int(num_frames)
    if target < 0:
        raise ValueError(f"num_frames must be >= 0, got {num_frames}")
    if target <= feats.shape[0]:
        return np.ascontiguousarray(feats[:target])
    pad = np.repeat(feats[-1:], target - feats.shape[0], axis=0)
    pad[:, ONSET_PEAK] = 0.0
    pad[:, BEAT] = 0.0
    return np.concatenate([feats, pad], axis=0)


def beat_frames(
    audio: np.ndarray, sr: int, start_bpm: float | None = None, tightness: float = 100.0
) -> np.ndarray:
    """Music beats as 30 fps frame indices ``(B,) int64`` — the same beats as the :data:`BEAT`
    column of :func:`music_features` (for the BAS metric), limited to ``floor(duration * 30)``."""
    y, total = _prepare(audio, sr)
    beats = _beats(_envelope(y), start_bpm, tightness)
    return beats[beats < total]


def music_features_at(audio: np.ndarray, sr: int, start: float, num_frames: int, **kwargs) -> np.ndarray:
    """``(num_frames, 35)`` music features whose row ``f`` is centred at ``start + f / 30`` s.

    The one place where music is aligned to motion (the dataset builder and the pipeline both
    call it): features are computed on the whole track, after dropping its first
    ``start mod 1/30`` s so that frame ``floor(start * 30)`` falls exactly on ``start``, then
    sliced. The beat tracker therefore sees the whole song, not just the excerpt. Frames past the
    end of the audio are padded as in :func:`music_features`. ``kwargs`` go to it.
    """
    if start < 0:
        raise ValueError(f"start must be >= 0 s, got {start}")
    if num_frames < 0:
        raise ValueError(f"num_frames must be >= 0, got {num_frames}")
    k = int(math.floor(start * FPS + 1e-9))
    lead = int(round((start - k / FPS) * sr))
    feats = music_features(np.asarray(audio)[..., lead:], sr, num_frames=k + int(num_frames), **kwargs)
    return np.ascontiguousarray(feats[k : k + int(num_frames)])
