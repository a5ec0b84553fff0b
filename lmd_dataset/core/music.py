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

**Recipes.** ``recipe="edge35"`` is the table above (the default, and what every checkpoint
saved before recipes existed was trained on). ``recipe="beat41"`` appends six continuous,
beat-aware columns, so a model sees where it is inside the beat and the bar instead of sparse
one-hot beat frames. They come from a finer beat tracker (:func:`estimate_beat_grid`: 120 fps
onset envelope, a starting tempo that does not favour 2:3 relatives of fast music), which
also gives ``beat41``'s :data:`BEAT` column; the other 34 columns are ``edge35``'s exactly:

=============  =======  =========================================================
BEAT_PHASE     2        ``sin, cos`` of 2π × beat phase (0 on each tracked beat, linear
                        in time between beats; extrapolated at the ends with the
                        neighbouring beat interval; both 0 when no beat is found)
BAR_PHASE      2        ``sin, cos`` of 2π × bar phase (4 beats per bar, 0 on the estimated
                        downbeats, see :func:`estimate_beat_grid`)
ONSET_SMOOTH   1        the onset envelope smoothed by a Gaussian of σ = 2 frames
TEMPO          1        ``log2(local BPM / 120)`` (median of the surrounding 8 beat intervals)
=============  =======  =========================================================

A model's config names its recipe (``LMDDenoiser.config.music_recipe``) and the pipeline
computes exactly that recipe, so old and new checkpoints both get the features they were
trained on.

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def default_numba_cache_dir() -> str:
    """Where librosa's numba kernels are cached unless ``NUMBA_CACHE_DIR`` says otherwise:
    ``$XDG_CACHE_HOME/justlmd/numba`` (default ``~/.cache/justlmd/numba``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "justlmd", "numba")


# librosa's numba kernels compile on first use (10–20 s); a writable cache keeps later runs warm
# even when site-packages is read-only. Must be set before numba is imported.
os.environ.setdefault("NUMBA_CACHE_DIR", default_numba_cache_dir())

__all__ = [
    "FPS",
    "default_numba_cache_dir",
    "prepare_audio",
    "MUSIC_SR",
    "HOP",
    "MUSIC_DIM",
    "ONSET_ENV",
    "MFCC",
    "CHROMA",
    "ONSET_PEAK",
    "BEAT",
    "BEAT_PHASE",
    "BAR_PHASE",
    "ONSET_SMOOTH",
    "TEMPO",
    "MUSIC_RECIPES",
    "DEFAULT_RECIPE",
    "BeatGrid",
    "estimate_beat_grid",
    "music_dim",
    "load_audio",
    "music_features",
    "music_features_at",
    "beat_frames",
    "num_music_frames",
    "load_audio_span",
    "audio_duration",
    "EXCERPT_CONTEXT_S",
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
BEAT_PHASE = slice(35, 37)
BAR_PHASE = slice(37, 39)
ONSET_SMOOTH = slice(39, 40)
TEMPO = slice(40, 41)
BEATS_PER_BAR = 4

#: Music feature recipes by name -> width. "edge35" is EDGE's baseline and the default.
MUSIC_RECIPES: dict[str, int] = {"edge35": 35, "beat41": 41}
DEFAULT_RECIPE = "edge35"


def music_dim(recipe: str = DEFAULT_RECIPE) -> int:
    """Width of the music features of ``recipe`` (ValueError naming the known recipes)."""
    try:
        return MUSIC_RECIPES[recipe]
    except KeyError:
        raise ValueError(f"unknown music recipe {recipe!r}; known: {', '.join(MUSIC_RECIPES)}") from None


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
        # "Error opening '<path>': Format not recognised." -> "Format not recognised"
        errors.append(f"soundfile: {str(exc).replace(f'Error opening {str(path)!r}: ', '').rstrip('.')}")
    if y is None:
        try:
            import librosa

            with warnings.catch_warnings():
                # librosa warns "PySoundFile failed. Trying audioread instead." — that is the plan.
                warnings.simplefilter("ignore")
                data, file_sr = librosa.load(str(path), sr=None, mono=False)
            y = np.atleast_2d(np.asarray(data, dtype=np.float32))
        except Exception as exc:
            # audioread's NoBackendError has an empty message: name the exception instead.
            errors.append(f"audioread: {str(exc).strip() or type(exc).__name__}")
    if y is None:
        raise ValueError(
            f"{path}: cannot decode audio ({'; '.join(errors)}); is it really an audio file "
            "(wav, mp3, ogg, flac)?"
        )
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


def prepare_audio(audio: np.ndarray, sr: int) -> tuple[np.ndarray, int]:
    """``(mono at MUSIC_SR, T)``: the audio the music features are computed on, and its frame
    count T = floor(duration * 30) from the original samples.

    Raises:
        ValueError: audio too short for the features.
    """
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


@dataclass(frozen=True)
class BeatGrid:
    """Tracked beats of a song at 30 fps and the estimated bar position.

    Attributes:
        beats: ``(B,) float64`` beat positions in 30 fps frames (fractional; frame ``f`` is
            centred at ``f / 30`` s), increasing.
        downbeat: index in ``beats`` of the first downbeat (0..3): beats ``downbeat + 4 m`` start
            the bars.
        tempo: median tempo, beats per minute (0 when fewer than two beats were found).
    """

    beats: np.ndarray
    downbeat: int
    tempo: float

    def beat_times(self) -> np.ndarray:
        """``(B,)`` beat times in seconds."""
        return self.beats.astype(np.float64) / FPS

    def downbeat_times(self) -> np.ndarray:
        """Seconds of the estimated downbeats (bar starts)."""
        return self.beat_times()[self.downbeat :: BEATS_PER_BAR]

    def phases(self, num_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per frame ``(beat index, bar phase, local BPM)``, each ``(num_frames,) float64``.

        The beat index is fractional (integers on the beats, linear in time between them, and
        extrapolated before the first / after the last beat with the nearest interval); the bar
        phase is in [0, 1) with 0 on the downbeats. With fewer than two beats all three are NaN.
        """
        b = self.beats.astype(np.float64)
        f = np.arange(int(num_frames), dtype=np.float64)
        if b.size < 2:
            nan = np.full(f.shape, np.nan)
            return nan, nan.copy(), nan.copy()
        idx = np.arange(b.size, dtype=np.float64)
        k = np.interp(f, b, idx)
        k = np.where(f < b[0], (f - b[0]) / (b[1] - b[0]), k)
        k = np.where(f > b[-1], idx[-1] + (f - b[-1]) / (b[-1] - b[-2]), k)
        bar = np.mod(k - self.downbeat, BEATS_PER_BAR) / BEATS_PER_BAR
        intervals = np.diff(b)
        # Local tempo: the median of the 8 beat intervals around each beat, robust to a missed or
        # doubled beat; held constant between beats.
        pad = np.pad(intervals, (4, 4), mode="edge")
        win = np.lib.stride_tricks.sliding_window_view(pad, 8)[: intervals.size]
        local = np.median(win, axis=1)
        j = np.clip(np.floor(k).astype(np.int64), 0, intervals.size - 1)
        bpm = 60.0 * FPS / local[j]
        return k, bar, bpm


def _downbeat_offset(y: np.ndarray, envelope: np.ndarray, beats: np.ndarray) -> int:
    """Which of the first four beats is a downbeat: the phase (mod 4) whose beats carry the most
    harmonic change (chords and bass notes change on bar lines) plus, at half weight,
    low-frequency onset (kick drums). Measured on LMD-Synth's MIDI songs (exact downbeats): the
    harmonic terms alone find the bar phase on 8 of 8 songs, kick onsets alone on 4 of 8 (a
    four-on-the-floor kick marks every beat), so they only break ties."""
    import librosa

    if beats.size < 2 * BEATS_PER_BAR:
        return 0
    low = librosa.onset.onset_strength(y=y, sr=MUSIC_SR, hop_length=HOP, n_mels=32, fmax=200.0)
    spec = np.abs(librosa.stft(y, n_fft=4096, hop_length=HOP)) ** 2
    freqs = librosa.fft_frequencies(sr=MUSIC_SR, n_fft=4096)
    # tuning=0: librosa would otherwise estimate the tuning by pitch tracking (piptrack) twice,
    # about 60 % of the whole beat41 analysis. Only changes between neighbouring beats' chroma
    # count here, and a fraction of a chroma bin does not move them: the chosen bar phase was the
    # same with and without the estimate on 159 of 159 spans of 60 beats (the 8 reserved
    # recordings and every second LMD-Synth 2 song, first 2 min; one-off check, 2026-12-15).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        chroma = librosa.feature.chroma_stft(S=spec, sr=MUSIC_SR, hop_length=HOP, n_fft=4096, tuning=0.0)
        bass = librosa.feature.chroma_stft(
            S=spec * (freqs[:, None] < 300.0), sr=MUSIC_SR, hop_length=HOP, n_fft=4096, tuning=0.0
        )
    n = min(low.shape[0], chroma.shape[1])
    b = beats[beats < n]
    if b.size < 2 * BEATS_PER_BAR:
        return 0

    def change(c: np.ndarray) -> np.ndarray:
        # 1 - cosine similarity of the mean chroma of each beat span and the previous one.
        sync = librosa.util.sync(c[:, :n], b, aggregate=np.mean)[:, 1 : b.size + 1]
        sync = sync / np.maximum(np.linalg.norm(sync, axis=0, keepdims=True), 1e-9)
        return np.concatenate([[0.0], 1.0 - np.sum(sync[:, 1:] * sync[:, :-1], axis=0)])

    def z(v: np.ndarray) -> np.ndarray:
        return (v - v.mean()) / max(float(v.std()), 1e-9)

    lo = np.max(np.stack([low[np.clip(b + d, 0, n - 1)] for d in (-1, 0, 1)]), axis=0)
    score = z(change(chroma)) + z(change(bass)) + 0.5 * z(lo)
    per = [float(np.mean(score[o::BEATS_PER_BAR])) for o in range(BEATS_PER_BAR)]
    return int(np.argmax(per))


TEMPO_RANGE = (60.0, 200.0)  # BPM searched by the beat41 tracker


_CHROMA_POOL = None


def _forget_chroma_pool() -> None:
    # A forked child inherits the executor object but not its thread: submitting to it would
    # wait forever (a dataset build or LMD-Synth with fork workers after the parent computed
    # features). The child makes its own on first use.
    global _CHROMA_POOL
    _CHROMA_POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_chroma_pool)


def _chroma_pool():
    """One worker thread for the CQT chroma (created on first use, shared by all calls)."""
    global _CHROMA_POOL
    if _CHROMA_POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _CHROMA_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lmd-chroma")
    return _CHROMA_POOL


def _fine_beats(
    y: np.ndarray, tightness: float, envelope: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """The ``beat41`` tracker: beat times (s, float64) and the tempo it tracked (BPM).

    The same onset envelope and dynamic-programming tracker as EDGE's (:func:`_beats`), with
    another starting tempo: the strongest periodicity between 60 and 200 BPM. librosa's default
    log-normal prior around 120 BPM settles on a 2:3 relative of fast music (measured: 113 BPM
    for 170 BPM rock songs), which no dance can lock to; only when the strongest periodicity
    and the prior's choice are an octave apart does the one nearer 120 BPM win (an octave
    error still leaves a dance on every other beat, or on every beat and the off-beat). A
    4x finer onset envelope (hop 128) was tried and dropped: it made the tracker follow
    hi-hat off-beats on MIDI songs.
    """
    import librosa
    from scipy import stats

    env = _envelope(y) if envelope is None else envelope
    if not np.any(env > 0):
        return np.zeros(0), 0.0
    lo, hi = TEMPO_RANGE
    strongest = float(
        np.atleast_1d(
            librosa.feature.tempo(
                onset_envelope=env, sr=MUSIC_SR, hop_length=HOP, prior=stats.uniform(lo, hi - lo)
            )
        )[0]
    )
    moderate = float(np.atleast_1d(librosa.feature.tempo(onset_envelope=env, sr=MUSIC_SR, hop_length=HOP))[0])
    bpm = strongest
    if (
        strongest > 0 and moderate > 0 and abs(abs(math.log2(strongest / moderate)) - 1.0) < 0.12
    ):  # 30 fps lags: ~7 %
        bpm = min((strongest, moderate), key=lambda b: abs(math.log2(b / 120.0)))
    if not (math.isfinite(bpm) and bpm > 0):
        bpm = 120.0
    _, beats = librosa.beat.beat_track(
        onset_envelope=env, sr=MUSIC_SR, hop_length=HOP, start_bpm=bpm, tightness=tightness, units="time"
    )
    beats = np.asarray(beats, dtype=np.float64)
    tempo = float(60.0 / np.median(np.diff(beats))) if beats.size >= 2 else 0.0
    return beats, tempo


def _grid(y: np.ndarray, envelope: np.ndarray, tightness: float) -> BeatGrid:
    times, tempo = _fine_beats(y, tightness, envelope)
    frames = times * FPS
    coarse = np.unique(np.round(frames).astype(np.int64))
    down = _downbeat_offset(y, envelope, coarse) if coarse.size == frames.size else 0
    return BeatGrid(beats=frames, downbeat=down, tempo=tempo)


def estimate_beat_grid(audio: np.ndarray, sr: int, tightness: float = 100.0) -> BeatGrid:
    """Beats, median tempo and a downbeat estimate: the grid the ``beat41`` recipe encodes
    (:func:`_fine_beats`; not EDGE's tracker of the ``edge35`` :data:`BEAT` column).

    The downbeat is the beat phase (mod 4, i.e. 4/4 is assumed) whose beats carry the most
    harmonic change plus low-frequency onset strength. Beats are limited to the audio's
    ``floor(duration * 30)`` frames.
    """
    y, total = prepare_audio(audio, sr)
    g = _grid(y, _envelope(y), tightness)
    keep = g.beats < total
    return BeatGrid(beats=g.beats[keep], downbeat=g.downbeat if keep.sum() > g.downbeat else 0, tempo=g.tempo)


def _beat_columns(grid: BeatGrid, envelope: np.ndarray, n: int) -> np.ndarray:
    """The six extra columns of the ``beat41`` recipe, ``(n, 6)`` float32."""
    from scipy.ndimage import gaussian_filter1d

    out = np.zeros((n, 6), dtype=np.float32)
    out[:, 4] = gaussian_filter1d(envelope[:n].astype(np.float64), sigma=2.0, mode="nearest")
    k, bar, bpm = grid.phases(n)
    if not np.all(np.isfinite(k)):
        return out  # no beat found: phases and tempo stay 0
    out[:, 0] = np.sin(2 * np.pi * k)
    out[:, 1] = np.cos(2 * np.pi * k)
    out[:, 2] = np.sin(2 * np.pi * bar)
    out[:, 3] = np.cos(2 * np.pi * bar)
    out[:, 5] = np.log2(np.clip(bpm, 20.0, 400.0) / 120.0)
    return out


def music_features(
    audio: np.ndarray,
    sr: int,
    num_frames: int | None = None,
    start_bpm: float | None = None,
    tightness: float = 100.0,
    recipe: str = DEFAULT_RECIPE,
) -> np.ndarray:
    """The per-frame music features at 30 fps (EDGE's 35-d baseline, or another recipe).

    Args:
        audio: waveform, ``(N,)`` or ``(C, N)`` / ``(N, C)`` (averaged to mono), any scale.
        sr: its sample rate in Hz (resampled to 15360 Hz).
        num_frames: crop or pad to this many frames (padding repeats the last frame's continuous
            features and leaves the one-hots at 0; ``beat41``'s phases keep advancing at the
            last tempo). Default ``floor(duration * 30)``.
        start_bpm: beat tracker's starting tempo; None estimates it from the onset envelope.
        tightness: beat tracker's tightness (EDGE uses 100).
        recipe: ``"edge35"`` (default) or ``"beat41"`` (see the module docstring).

    Returns:
        ``(T, D)`` float32 (D = 35 or 41), columns per :data:`ONSET_ENV`, :data:`MFCC`,
        :data:`CHROMA`, :data:`ONSET_PEAK`, :data:`BEAT` (then :data:`BEAT_PHASE`,
        :data:`BAR_PHASE`, :data:`ONSET_SMOOTH`, :data:`TEMPO`); row ``f`` is centred at ``f / 30`` s.

    Raises:
        ValueError: empty, NaN/inf, too short (< 0.13 s), or badly shaped audio; unknown recipe.
    """
    import librosa

    dim = music_dim(recipe)
    y, total = prepare_audio(audio, sr)
    target = total if num_frames is None else int(num_frames)
    if target < 0:
        raise ValueError(f"num_frames must be >= 0, got {num_frames}")
    with warnings.catch_warnings():
        # Short clips and silence make the CQT's low octaves warn (n_fft > signal, no pitch to
        # tune on); the result is still defined (finite), so these are noise here. Set here, on
        # the calling thread, for the chroma worker too: warning filters are process-wide, and a
        # catch_warnings on the worker could restore them out of order.
        warnings.filterwarnings("ignore", message=r"n_fft=\d+ is too large", category=UserWarning)
        warnings.filterwarnings("ignore", message="Trying to estimate tuning", category=UserWarning)
        # The CQT chroma is the largest single cost: it runs on a second thread (numpy and the
        # FFTs release the GIL) while the rest is computed here.
        chroma_job = _chroma_pool().submit(
            librosa.feature.chroma_cens, y=y, sr=MUSIC_SR, hop_length=HOP, n_chroma=12
        )
        try:
            # One log-mel spectrogram for the onset envelope and the MFCC: librosa computes
            # exactly this one (2048-point STFT, 128 Slaney mel bands, dB re 1 with an 80 dB
            # floor) inside each of onset_strength(y=) and mfcc(y=), so sharing it changes no value.
            mel_db = librosa.power_to_db(librosa.feature.melspectrogram(y=y, sr=MUSIC_SR, hop_length=HOP))
            envelope = librosa.onset.onset_strength(S=mel_db, sr=MUSIC_SR, hop_length=HOP)
            mfcc = librosa.feature.mfcc(S=mel_db, sr=MUSIC_SR, n_mfcc=20)
            del mel_db
            peaks = librosa.onset.onset_detect(
                onset_envelope=envelope, sr=MUSIC_SR, hop_length=HOP, units="frames"
            )
            if recipe == "edge35":
                beats = _beats(envelope, start_bpm, tightness)
                grid = None
            else:
                # start_bpm is EDGE's tracker's; the beat41 tracker picks its own starting tempo.
                grid = _grid(y, envelope, tightness)
                beats = np.unique(np.round(grid.beats).astype(np.int64))
        finally:
            chroma = chroma_job.result()
    n = min(envelope.shape[0], mfcc.shape[1], chroma.shape[1])
    peak_onehot = np.zeros(n, dtype=np.float32)
    peak_onehot[peaks[peaks < n]] = 1.0
    beat_onehot = np.zeros(n, dtype=np.float32)
    beat_onehot[beats[beats < n]] = 1.0
    cols = [envelope[:n, None], mfcc[:, :n].T, chroma[:, :n].T, peak_onehot[:, None], beat_onehot[:, None]]
    if grid is not None:
        # Computed over max(n, target) frames so that padding continues the phases.
        cols.append(
            _beat_columns(grid, np.pad(envelope, (0, max(0, target - n)), mode="edge"), max(n, target))
        )
    base = np.concatenate(cols[:5], axis=1).astype(np.float32)
    if target <= n:
        feats = base[:target]
    else:
        pad = np.repeat(base[-1:], target - n, axis=0)
        pad[:, ONSET_PEAK] = 0.0
        pad[:, BEAT] = 0.0
        feats = np.concatenate([base, pad], axis=0)
    if grid is not None:
        feats = np.concatenate([feats, cols[5][:target]], axis=1)
    assert feats.shape[1] == dim
    return np.ascontiguousarray(feats, dtype=np.float32)


def beat_frames(
    audio: np.ndarray, sr: int, start_bpm: float | None = None, tightness: float = 100.0
) -> np.ndarray:
    """Music beats as 30 fps frame indices ``(B,) int64`` — the same beats as the :data:`BEAT`
    column of :func:`music_features` (for the BAS metric), limited to ``floor(duration * 30)``."""
    y, total = prepare_audio(audio, sr)
    beats = _beats(_envelope(y), start_bpm, tightness)
    return beats[beats < total]


#: Seconds analysed on each side of an excerpt by ``music_features_at(..., context=...)`` and
#: decoded around it by :func:`load_audio_span` (what the pipeline uses).
EXCERPT_CONTEXT_S = 10.0


def music_features_at(
    audio: np.ndarray, sr: int, start: float, num_frames: int, context: float | None = None, **kwargs
) -> np.ndarray:
    """``(num_frames, D)`` music features (``recipe=`` in ``kwargs``, default ``edge35``) whose row ``f`` is centred at ``start + f / 30`` s.

    The one place where music is aligned to motion (the dataset builder and the pipeline both
    call it).

    ``context=None`` (the default; what the dataset builder uses): features are computed on the
    whole track, after dropping its first ``start mod 1/30`` s so that frame ``floor(start * 30)``
    falls exactly on ``start``, then sliced. The beat tracker therefore sees the whole song.

    ``context=c`` seconds (the pipeline passes :data:`EXCERPT_CONTEXT_S` = 10 s): only
    ``[start - c, start + num_frames / 30 + c]`` of the audio (cut at its ends) is analysed,
    on the same frame grid, and the span is sliced out of that, so the cost follows the excerpt,
    not the song. 10 s covers what reaches across frames: the STFT and CQT windows and the
    chroma smoothing (under 1 s), the tempo estimate's 8 s autocorrelation window, and a few
    beats for the beat tracker's dynamic programme to settle at both ends. Inside the span the
    frame-local quantities equal the whole-track features (float round-off); what the recipes
    compute once per analysed signal is then computed on the analysed window instead: the tempo
    the beat trackers lock to, the onset envelope's scale (beat tracker, onset-peak threshold),
    the log-mel floor 80 dB under its loudest bin (onset envelope, MFCC), chroma's tuning and
    ``beat41``'s downbeat phase. Where those agree with the whole song's (steady music), the
    features agree; where a song changes tempo, feel or loudness, the excerpt's beats and onset
    peaks follow the excerpt (measured agreement: tests/test_music.py, benchmarks/bench_excerpt.py).
    ``context=None`` reproduces whole-track features exactly.

    Frames past the end of the audio are padded as in :func:`music_features`. ``kwargs`` go to it.
    """
    if start < 0:
        raise ValueError(f"start must be >= 0 s, got {start}")
    if num_frames < 0:
        raise ValueError(f"num_frames must be >= 0, got {num_frames}")
    k = int(math.floor(start * FPS + 1e-9))
    if context is None:
        lead = int(round((start - k / FPS) * sr))
        feats = music_features(np.asarray(audio)[..., lead:], sr, num_frames=k + int(num_frames), **kwargs)
        return np.ascontiguousarray(feats[k : k + int(num_frames)])
    if not (math.isfinite(context) and context >= 0):
        raise ValueError(f"context must be a finite number of seconds >= 0 (or None), got {context}")
    y = np.asarray(audio)
    pad = int(math.ceil(context * FPS - 1e-9))
    before = min(pad, k)  # context frames before the span, on the same frame grid
    first = int(round((start - before / FPS) * sr))
    last = int(round((start + (int(num_frames) + pad) / FPS) * sr)) + 1
    feats = music_features(
        y[..., first : min(last, y.shape[-1])], sr, num_frames=before + int(num_frames), **kwargs
    )
    return np.ascontiguousarray(feats[before : before + int(num_frames)])


#: Containers whose decoders seek to an exact sample (libsndfile), so a span decodes alone.
_SEEKABLE_FORMATS = frozenset({"WAV", "WAVEX", "W64", "RF64", "AIFF", "CAF", "FLAC", "OGG"})


def audio_duration(path: str | os.PathLike) -> float:
    """Length of an audio file in seconds, from its header where libsndfile reads it (no
    decoding), else by decoding it with :func:`load_audio` (which names the file on errors)."""
    try:
        import soundfile

        info = soundfile.info(str(path))
        if info.frames > 0 and info.samplerate > 0:
            return info.frames / info.samplerate
    except Exception:  # missing, unreadable or not libsndfile's: the general loader says which
        pass
    y, sr = load_audio(path)
    return y.shape[-1] / sr


def load_audio_span(
    path: str | os.PathLike, start: float, end: float, mono: bool = True
) -> tuple[np.ndarray, int, float, float]:
    """Decode only ``[start, end)`` seconds of an audio file where its container allows it.

    WAV/AIFF/CAF, FLAC and Ogg (Vorbis, Opus) seek to an exact sample through libsndfile, so
    only the span is decoded; anything else (mp3, m4a, ...) is decoded whole by
    :func:`load_audio` and cut. Times are clipped to the file.

    Args:
        path: audio file.
        start, end: the span in seconds (file time).
        mono: average the channels.

    Returns:
        ``(audio, sr, offset, duration)``: ``audio`` as :func:`load_audio` returns it (float32,
        ``(N,)`` mono or ``(C, N)``) for the span, ``offset`` the file time of its first sample
        (seconds, a whole number of samples), ``duration`` the whole file's length (seconds).

    Raises:
        FileNotFoundError, ValueError: as :func:`load_audio`.
    """
    path = Path(path)
    info = None
    try:
        import soundfile

        if path.is_file() and path.stat().st_size > 0:
            info = soundfile.info(str(path))
    except Exception:  # not something libsndfile reads: the general loader names the problem
        info = None
    if info is None or info.format not in _SEEKABLE_FORMATS or info.frames <= 0 or info.samplerate <= 0:
        y, sr = load_audio(path, sr=None, mono=mono)
        n = y.shape[-1]
        a = min(max(int(math.floor(start * sr)), 0), n)
        b = min(max(int(math.ceil(end * sr)), a), n)
        return np.ascontiguousarray(y[..., a:b]), sr, a / sr, n / sr
    import soundfile

    sr, n = int(info.samplerate), int(info.frames)
    a = min(max(int(math.floor(start * sr)), 0), n)
    b = min(max(int(math.ceil(end * sr)), a), n)
    with soundfile.SoundFile(str(path)) as fh:
        fh.seek(a)
        data = fh.read(b - a, dtype="float32", always_2d=True)
    y = np.ascontiguousarray(data.T)  # (C, N)
    if y.shape[-1] == 0:
        raise ValueError(f"{path}: no audio between {start:.2f} and {end:.2f} s (the file is {n / sr:.2f} s)")
    _check_samples(y, str(path))
    if mono:
        y = y.mean(axis=0)
    return np.ascontiguousarray(y, dtype=np.float32), sr, a / sr, n / sr
