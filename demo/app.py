"""JustLMD Gradio demo (a Hugging Face Space entry): a song and its lyrics in, a 3D dance out.

Run it with ``justlmd demo`` / ``python -m justlmd.demo.cli`` (options), or ``python demo/app.py``
(the environment's defaults); tests build it with
:func:`build_demo`. Two requests are in flight at once (``queue`` concurrency
:data:`DANCE_CONCURRENCY`, bounded waiting line), but each model serves one at a time, so one
request's video is drawn while the next one dances; every request writes into its own temporary
folder:

* ``dance_<song>_<start>s.mp4``: the dance (H.264) with the song excerpt and lyric captions
  (``justlmd.pipelines.export.video.render_video``);
* ``dance_<song>_<start>s.glb``: the animated figure for 3D tools (``write_glb``); the page's 3D
  view draws the skeleton itself on a canvas (``justlmd.demo.viewer3d``, no WebGL needed);
* ``dance_<song>_<start>s.bvh`` / ``.npz``: downloads (``write_bvh``, SMPL ``Motion.save_npz``);
* ``timeline.png``: music beats, lyric lines and the dancer's speed over the excerpt.

Nothing is fetched from the network: analytics are off before gradio is imported, the model is
a local folder (``--model``, ``$JUSTLMD_MODEL`` or the bundled ``pipelines/pretrained/lmd-synth-tiny``)
and the theme's fonts are gradio's bundled ones. The model is loaded once per process.
"""

from __future__ import annotations

import os

# Before gradio is imported: with analytics on it calls home (version check, telemetry).
os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")

import functools  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING, Any  # noqa: E402

# ``python demo/app.py`` from a checkout without an install: make ``justlmd`` importable (the
# repository root holds ``justlmd/``). Installed, this file's grandparent is ``justlmd/`` itself
# and nothing is added (its subpackages must not become top-level modules).
_root = Path(__file__).resolve().parents[1]
if (_root / "justlmd" / "__init__.py").is_file() and str(_root) not in sys.path:
    sys.path.insert(0, str(_root))

import gradio as gr  # noqa: E402
import numpy as np  # noqa: E402

from justlmd.pipelines import defaults  # noqa: E402  (light: constants only)

if TYPE_CHECKING:
    from justlmd.lmd_dataset.core.lyrics import LyricLine
    from justlmd.pipelines.pipeline_lmd import LMDPipeline

log = logging.getLogger("justlmd.demo")

HERE = Path(__file__).resolve().parent
EXAMPLES_DIR = HERE / "examples"
MAX_SECONDS_CPU = 60.0  # per request; 20 s of dance took ~30 s on 2 CPU cores at the defaults
MAX_SECONDS_GPU = 180.0
MIN_SECONDS = 1.0  # the pipeline needs at least a second of music
DEFAULT_SECONDS = 20.0
DEFAULT_STEPS = defaults.NUM_INFERENCE_STEPS
MAX_STEPS = 200
DEFAULT_QUEUE_SIZE = 16
# Requests in flight at once (generate and edit together). Each model still runs one request at a
# time (its run lock); the second request's model run overlaps the first one's video rendering,
# which is single-threaded, so two keep two cores busy without oversubscribing them.
DANCE_CONCURRENCY = 2
VIDEO_SIZE = (640, 480)
LYRICS_TYPES = (".lrc", ".srt", ".txt", ".json")
BODIES = {"mannequin": "mannequin", "stick figure": "stick"}
DEFAULT_SCHEDULER = "model default"
#: The sampler choice that runs the distilled few-step student instead of the diffusion model.
FAST_SAMPLER = "fast: distilled student"
#: The demo's edits of the current dance (the Edit part of the page).
EDIT_MODES = (
    "Re-dance a time span",
    "Keep the upper body, re-dance the legs",
    "Keep the legs, re-dance the upper body",
)
# Request folders older than this are removed (the page says so); $JUSTLMD_DEMO_KEEP_SECONDS
# shortens it (the soak benchmark shows the folders stay bounded).
KEEP_OUTPUTS_SECONDS = float(os.environ.get("JUSTLMD_DEMO_KEEP_SECONDS", 3600.0))
PRUNE_EVERY_SECONDS = int(min(600.0, max(5.0, KEEP_OUTPUTS_SECONDS / 4)))  # a served demo looks this often
OUTPUT_ROOT = Path(tempfile.gettempdir()) / "justlmd-demo"

THEME = gr.themes.Soft(primary_hue="violet", secondary_hue="sky", neutral_hue="slate")
CSS = """
.gradio-container {max-width: 1280px !important; margin: auto;}
#jl-header h1 {margin-bottom: 0.1em;}
#jl-header p {margin: 0.2em 0;}
#jl-note {border-left: 4px solid var(--color-accent); padding: 0.4em 0.9em; border-radius: 6px;
          background: var(--block-background-fill);}
#jl-status {min-height: 2.5em;}
#jl-generate {font-size: 1.1em;}
"""
# theme/css/js moved from Blocks() to launch() in gradio 6; max_file_size bounds uploads.
LAUNCH_KWARGS: dict[str, Any] = {"theme": THEME, "css": CSS, "max_file_size": "60mb"}


# --------------------------------------------------------------------------------------------
# the model, once per process

_PIPELINES: dict[str, LMDPipeline] = {}
_PIPELINES_LOCK = threading.Lock()
_RUN_LOCKS: dict[int, threading.Lock] = {}  # id(pipeline) -> lock: one request at a time per pipeline


def _run_lock(pipe: LMDPipeline) -> threading.Lock:
    with _PIPELINES_LOCK:
        return _RUN_LOCKS.setdefault(id(pipe), threading.Lock())


def resolve_model_path(model: str | os.PathLike | None = None) -> Path:
    """The pipeline folder: ``model``, else ``$JUSTLMD_MODEL``, else the bundled model.

    Raises:
        FileNotFoundError: the folder has no ``model_index.json`` (the message says what to pass).
    """
    if model:
        path, where = Path(model), "--model"
    elif os.environ.get("JUSTLMD_MODEL"):
        path, where = Path(os.environ["JUSTLMD_MODEL"]), "$JUSTLMD_MODEL"
    else:
        from justlmd.pipelines.bundled import default_model_path

        path, where = default_model_path(), "the bundled model"
    if not (path / "model_index.json").is_file():
        raise FileNotFoundError(
            f"{where} {path}: no model_index.json there; pass a folder written by "
            "LMDPipeline.save_pretrained or justlmd train (justlmd demo --model DIR, or set JUSTLMD_MODEL)"
        )
    return path.resolve()


def _fast_pipeline(
    fast_model: LMDPipeline | str | os.PathLike | bool | None,
    model_path: Path | None,
    device: str | None,
    warm_up: bool = True,
) -> LMDPipeline | None:
    """The distilled student the demo offers (see :func:`build_demo`'s ``fast_model``)."""
    from justlmd.pipelines.bundled import fast_model_path, student_of
    from justlmd.pipelines.pipeline_lmd import LMDPipeline

    if fast_model is False:
        return None
    if isinstance(fast_model, LMDPipeline):
        pipe = fast_model
    elif fast_model is None or fast_model is True:
        # A bundled teacher comes with its own student; True asks for the default's otherwise.
        bundled = student_of(model_path) or (fast_model_path() if fast_model is True else None)
        if bundled is None:
            return None
        pipe = get_pipeline(bundled, device, warm_up)
    else:
        pipe = get_pipeline(fast_model, device, warm_up)
    if not pipe.distillation:
        raise ValueError(
            f"{getattr(pipe, 'name_or_path', fast_model)}: not a distilled student (no distillation in its denoiser config)"
        )
    return pipe


def _warm_up(pipe: LMDPipeline) -> None:
    """One tiny generation, so the first visitor does not wait for one-off start-up costs
    (librosa's numba kernels, torch's first kernels): 1 s of quiet noise, one step."""
    import torch

    sr = 22050
    noise = np.random.default_rng(0).normal(0.0, 0.05, 2 * sr).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipe(
            noise,
            sampling_rate=sr,
            duration=1.0,
            num_inference_steps=1,
            generator=torch.Generator().manual_seed(0),
        )


def default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def say(message: str) -> None:
    """A start-up line on stderr (``justlmd demo`` shows each stage and its time) and in the log."""
    print(f"JustLMD demo: {message}", file=sys.stderr, flush=True)
    log.info(message)


def get_pipeline(
    model: str | os.PathLike | None = None, device: str | None = None, warm_up: bool = True
) -> LMDPipeline:
    """The pipeline for ``model`` (see :func:`resolve_model_path`), loaded once per process and
    device; later calls return the same object. Each loading stage is reported with its time
    (:func:`say`). ``warm_up`` False leaves the one-off first-run costs to :func:`warm_up_pipeline`
    (the demo runs it in the background once the page is up)."""
    path = resolve_model_path(model)
    device = device or default_device()
    key = f"{path}|{device}"
    with _PIPELINES_LOCK:
        if key not in _PIPELINES:
            # diffusers only instantiates components from modules that are already imported.
            import justlmd.lmd_dataset.normalizer  # noqa: F401
            import justlmd.models.denoiser  # noqa: F401
            from justlmd.pipelines.pipeline_lmd import load_pipeline

            t0 = time.perf_counter()
            pipe = load_pipeline(path, device)
            pipe.set_progress_bar_config(disable=True)
            say(f"loaded {path.name} on {device} in {time.perf_counter() - t0:.1f} s")
            t = time.perf_counter()
            pipe.lyrics_encoder  # noqa: B018  (loads the text model now, not in the first request)
            say(f"loaded the lyrics encoder in {time.perf_counter() - t:.1f} s")
            _PIPELINES[key] = pipe
        pipe = _PIPELINES[key]
    if warm_up:
        warm_up_pipeline(pipe)
    return pipe


_WARM: set[int] = set()  # id(pipeline) of the warmed-up ones


def warm_up_pipeline(pipe: LMDPipeline) -> None:
    """Run :func:`_warm_up` once per pipeline (later calls return at once), holding the
    pipeline's run lock so a request that arrives meanwhile waits for it."""
    with _run_lock(pipe):
        if id(pipe) in _WARM:
            return
        t = time.perf_counter()
        _warm_up(pipe)
        _WARM.add(id(pipe))
        name = Path(str(getattr(pipe, "name_or_path", "") or "model")).name
        say(f"warmed up {name} (music kernels, first model run) in {time.perf_counter() - t:.1f} s")


# --------------------------------------------------------------------------------------------
# examples


def load_examples(folder: Path = EXAMPLES_DIR) -> list[dict]:
    """The example songs listed in ``folder/examples.json`` (see ``demo/make_examples.py``), each
    with absolute ``audio`` / ``lyrics`` paths and the LRC text as ``lrc``. ``[]`` if none."""
    manifest = folder / "examples.json"
    if not manifest.is_file():
        return []
    out = []
    for e in json.loads(manifest.read_text(encoding="utf-8"))["examples"]:
        audio, lyrics = folder / e["audio"], folder / e["lyrics"]
        if audio.is_file() and lyrics.is_file():
            out.append({**e, "audio": str(audio), "lyrics": str(lyrics), "lrc": lyrics.read_text("utf-8")})
    return out


# --------------------------------------------------------------------------------------------
# one request


@dataclass
class DemoResult:
    """What one generation produced (paths inside the request's folder)."""

    video: Path
    glb: Path
    bvh: Path
    npz: Path
    plot: Path
    status: str
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    view3d: str = ""  # the 3D view's joint positions (justlmd.demo.viewer3d.motion_payload)

    def outputs(self) -> tuple[str, str, list[str], str, str]:
        """The values of the UI's outputs: video, 3D view payload, downloads, timeline, status."""
        return (
            str(self.video),
            self.view3d,
            [str(self.bvh), str(self.npz), str(self.glb)],
            str(self.plot),
            self.status,
        )


def _user_error(message: str, title: str = "Error") -> gr.Error:
    """A ``gr.Error`` for a person's mistake: shown in the UI, no traceback in the server log."""
    return gr.Error(message, title=title, print_exception=False)


def _display_name(path: str | os.PathLike) -> str:
    return Path(path).name


def _clean(msg: str, path: str | os.PathLike | None) -> str:
    """A library message with the upload's temporary path shortened to its file name."""
    if path:
        msg = msg.replace(str(path), _display_name(path))
    return msg


def _safe_stem(path: str | os.PathLike) -> str:
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", Path(path).stem).strip("_")
    return stem[:40] or "song"


def _prune_outputs(root: Path, keep_seconds: float) -> None:
    if not root.is_dir():
        return
    now = time.time()
    for d in root.iterdir():
        try:
            if d.is_dir() and now - d.stat().st_mtime > keep_seconds:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def _keep_text(seconds: float) -> str:
    return (
        "an hour"
        if abs(seconds - 3600) < 1
        else (f"{seconds / 60:g} minutes" if seconds >= 120 else f"{seconds:g} s")
    )


def _prune_forever(root: Path, keep_seconds: float, every: float) -> None:
    """A served demo's janitor thread: old request folders go even when no request comes."""
    while True:
        time.sleep(every)
        _prune_outputs(root, keep_seconds)


def release_memory() -> None:
    """Give freed memory back to the system after a request. A request allocates and frees
    hundreds of MB of numpy / torch buffers of varying sizes from several threads; glibc keeps
    such freed blocks in per-thread arenas, so the server's resident size ratchets up request
    after request unless the arenas are trimmed (``malloc_trim``, glibc only)."""
    import gc

    gc.collect()
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim``, looked up once (``find_library`` runs ldconfig); None elsewhere."""
    import ctypes
    import ctypes.util

    libc_name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    try:
        return ctypes.CDLL(libc_name).malloc_trim if libc_name else None
    except (OSError, AttributeError):  # musl and others have no malloc_trim
        return None


def _whole(value, name: str, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi]``, else a message naming the setting and the limits."""
    limits = f"between {lo} and {hi}" if hi - lo < 10**6 else "a whole number"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _user_error(f"{name} must be {limits}, got {value!r}.", title="Bad setting")
    if value != int(value) or not lo <= value <= hi:
        raise _user_error(f"{name} must be {limits} (a whole number), got {value:g}.", title="Bad setting")
    return int(value)


def progress_status(frac: float, desc: str, elapsed: float) -> str:
    """The status line while a request runs: the stage, a bar with the percentage, the time."""
    frac = min(1.0, max(0.0, float(frac)))
    filled = int(round(frac * 20))
    # Block and shade characters (no emoji): every font the page may fall back to has them.
    bar = "█" * filled + "░" * (20 - filled)
    return f"**Working: {desc}**  \n{bar} {frac * 100:.0f} % · {elapsed:.0f} s"


def error_status(err: gr.Error) -> str:
    """The status line after a failed request: the error's title and message (it stays)."""
    title = getattr(err, "title", None) or "Error"
    message = getattr(err, "message", None) or str(err)
    return f"✕ **{title}:** {message}"


def _fmt_s(x: float) -> str:
    return f"{x:.1f} s" if x >= 0.95 else f"{x * 1000:.0f} ms"


@dataclass
class _Request:
    """One checked request: the decoded span of the song, its lyric lines and the settings."""

    song: str
    song_path: Path
    start: float
    duration: float
    excerpt: Any  # the pipeline's Excerpt: the song's span decoded once, its lyric lines
    seed: int
    scheduler: str | None
    body_style: str
    fast: bool
    pipe: Any
    sample_kw: dict
    edit_kw: dict
    timings: dict[str, float]

    # The excerpt's span, as the video and the timeline take it.
    @property
    def y(self) -> np.ndarray:
        """(N,) mono span of the song, from song time :attr:`offset`."""
        return self.excerpt.y

    @property
    def channels(self) -> np.ndarray:
        """(C, N) the same span with the song's channels (the video's sound)."""
        return self.excerpt.channels

    @property
    def sr(self) -> int:
        return self.excerpt.sr

    @property
    def offset(self) -> float:
        """Song time (s) of the span's first sample."""
        return self.excerpt.audio_start


class DanceDemo:
    """The demo's logic without the UI: validate inputs, run the pipeline, export, plot.

    Args:
        pipe: a loaded :class:`justlmd.pipelines.pipeline_lmd.LMDPipeline`.
        max_seconds: longest excerpt per request (seconds of dance).
        output_root: where the per-request folders go.
        model_name: shown in the page's footer.
        video_size: (width, height) of the video in pixels.
        fast_pipe: a distilled few-step student of ``pipe`` (``pipe.distillation`` set), run
            when the sampler is :data:`FAST_SAMPLER`; None: that choice is refused.
    """

    def __init__(
        self,
        pipe: LMDPipeline,
        max_seconds: float = MAX_SECONDS_CPU,
        output_root: Path = OUTPUT_ROOT,
        model_name: str = "",
        video_size: tuple[int, int] = VIDEO_SIZE,
        fast_pipe: LMDPipeline | None = None,
    ):
        if fast_pipe is not None and not fast_pipe.distillation:
            raise ValueError(
                "fast_pipe must be a distilled student (its denoiser config has no 'distillation')"
            )
        self.pipe = pipe
        self.fast_pipe = fast_pipe
        self.fast_model_name = str(getattr(fast_pipe, "name_or_path", "") or "distilled student")
        self.max_seconds = float(max_seconds)
        self.output_root = Path(output_root)
        self.model_name = model_name
        self.video_size = video_size
        self._lock = _run_lock(pipe)  # the pipeline (and its scheduler) serves one request at a time
        self._model_scheduler = pipe.scheduler
        self._schedulers: dict[str, Any] = {}
        # Measured cost on this machine per sampler kind ("fast" = the student): (seconds per
        # request, seconds per second of dance), from the start-up calibration and the requests since.
        self._pace: dict[str, tuple[float, float | None]] = {}

    # ---------------------------------------------------------------------------- pace

    def record_pace(self, kind: str, seconds: float, dance_seconds: float) -> None:
        """Fold one request's wall time into the measured cost of ``kind`` ("fast" or
        "diffusion"): a fixed part per request (from :meth:`calibrate`) plus a part per second of
        dance, the latter averaged over the requests since."""
        if dance_seconds <= 0 or not math.isfinite(seconds):
            return
        fixed, per_s = self._pace.get(kind, (0.0, None))
        pace = max(0.0, seconds - fixed) / dance_seconds
        self._pace[kind] = (fixed, pace if per_s is None else 0.5 * per_s + 0.5 * pace)

    def time_estimate(self, dance_seconds: float = DEFAULT_SECONDS) -> str:
        """How long a request of ``dance_seconds`` takes here with the default sampler, from the
        measured pace (the page shows this; nothing is a constant)."""
        kind = "fast" if self.fast_pipe is not None else "diffusion"
        fixed, per_s = self._pace.get(kind, (0.0, None))
        if per_s is None:
            return "the first request on this machine is timed, and its pace shown here"
        return (
            f"about {_fmt_s(max(1.0, fixed + per_s * dance_seconds))} for {dance_seconds:g} s of dance "
            "on this machine, as measured here"
        )

    def calibrate(self, lengths: tuple[float, float] = (2.0, 6.0)) -> float:
        """Time two whole requests (music only, the default sampler, video and downloads) of
        ``lengths`` seconds of synthetic music, and set the measured cost per request and per
        second of dance from them; returns the wall time. The start-up runs it so the page's
        first time estimate is measured, not guessed."""
        import soundfile

        sr = 22050
        t = np.arange(int((max(lengths) + 1.0) * sr)) / sr
        clicks = (np.sin(2 * np.pi * 220 * t) * (np.mod(t, 0.5) < 0.05)).astype(np.float32) * 0.3
        kind = "fast" if self.fast_pipe is not None else "diffusion"
        scheduler = FAST_SAMPLER if kind == "fast" else DEFAULT_SCHEDULER
        walls = []
        with tempfile.TemporaryDirectory() as tmp:
            song = Path(tmp) / "calibration.wav"
            soundfile.write(str(song), clicks, sr, subtype="PCM_16")
            for seconds in lengths:
                t0 = time.perf_counter()
                result = self.generate(str(song), duration=seconds, scheduler=scheduler)
                walls.append(time.perf_counter() - t0)
                shutil.rmtree(Path(result.video).parent, ignore_errors=True)
        (a, b), (wa, wb) = lengths, walls
        per_s = max(0.0, (wb - wa) / (b - a))
        self._pace[kind] = (max(0.0, wa - per_s * a), per_s)
        return sum(walls)

    # ---------------------------------------------------------------------------- inputs

    def _song_length(self, song: str | None) -> tuple[Path, float]:
        """The upload's path and length in seconds (from its header where the format has one)."""
        from justlmd.lmd_dataset.core.music import audio_duration

        if song is None or (isinstance(song, str) and not song.strip()):
            raise _user_error(
                "No song: upload an audio file (wav, mp3, ogg or flac) or record one, or click an example.",
                title="No audio",
            )
        path = Path(song)
        if not path.is_file():
            raise _user_error(f"The song file {path.name} was not found (upload it again).", title="No audio")
        try:
            return path, float(audio_duration(path))
        except Exception as exc:  # any decoder failure is the same thing to a user
            raise self._unreadable(path, exc) from exc

    @staticmethod
    def _unreadable(path: Path, exc: Exception) -> Exception:
        reason = _clean(str(exc), path)
        # The decoder's message starts with the file and ends with its own question; say each once.
        for prefix in (f"{_display_name(path)}: ", f"{path.name}: "):
            if reason.startswith(prefix):
                reason = reason[len(prefix) :]
        reason = re.sub(r";?\s*is it really an audio file[^?]*\?\s*$", "", reason).rstrip(" .;")
        return _user_error(
            f"Could not read the song {path.name}: {reason}. Use a wav, mp3, ogg or flac file.",
            title="Unreadable audio",
        )

    def _read_excerpt(self, path: Path, lines: list, start: float, duration: float, notes: list[str]):
        """The pipeline's :class:`~justlmd.pipelines.pipeline_lmd.Excerpt` of the request: the
        excerpt plus the music features' context decoded once (only that span where the container
        seeks: wav, flac, ogg), with the song's channels for the video; the pipeline's warnings
        about it (silence, lyrics outside it) go to ``notes``."""
        from justlmd.pipelines import LMDWarning
        from justlmd.pipelines.pipeline_lmd import prepare_excerpt

        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                ex = prepare_excerpt(str(path), lines or None, start=start, duration=duration)
        except ValueError as exc:  # the file's header was read (_song_length): a clear message
            raise _user_error(_clean(str(exc), str(path)), title="Cannot generate") from exc
        except Exception as exc:  # any other decoder failure is the same thing to a user
            raise self._unreadable(path, exc) from exc
        notes += [_clean(str(w.message), str(path)) for w in caught if issubclass(w.category, LMDWarning)]
        return ex

    def _read_lyrics(
        self, text: str | None, file: str | None, audio_seconds: float, start: float, duration: float,
        notes: list[str],
    ) -> list[LyricLine]:  # fmt: skip
        from justlmd.lmd_dataset.core.lyrics import LyricsFormatError, lyrics_from_any, shift_lines

        source: Any
        if file:
            source, where = Path(file), f"Lyrics file {_display_name(file)}"
            if text and text.strip():
                notes.append(f"lyrics taken from {_display_name(file)} (the text box was ignored)")
        elif text and text.strip():
            # A trailing newline makes lyrics_from_any read the box as content, never as a file
            # name (a visitor typing "/etc/hostname" must not get a server file as lyrics).
            source, where = text.rstrip("\n") + "\n", "Lyrics"
        else:
            notes.append("no lyrics given: the dance follows the music only")
            return []
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                lines = lyrics_from_any(source, duration=audio_seconds)
            untimed = any("no timestamps" in str(w.message) for w in caught)
            if untimed:
                # Untimed lines are spread over the excerpt being danced, not the whole song.
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    lines = shift_lines(lyrics_from_any(source, duration=duration), start)
                notes.append(f"lyrics have no time stamps: {len(lines)} lines spread evenly over the excerpt")
        except LyricsFormatError as exc:
            line = f", line {exc.line}" if exc.line is not None else ""
            shown = f": {exc.text!r}" if exc.text is not None else ""
            raise _user_error(
                f"{where}{line}: {exc.problem}{shown}. (LRC lines look like '[00:12.50] words'; "
                "plain lines without time stamps are spread evenly.)",
                title="Malformed lyrics",
            ) from exc
        except (ValueError, FileNotFoundError) as exc:
            raise _user_error(f"{where}: {_clean(str(exc), file)}", title="Malformed lyrics") from exc
        lines = [ln for ln in lines if ln.text.strip()]
        if not lines:
            what = f"the lyrics file {_display_name(file)}" if file else "the lyrics text"
            notes.append(f"{what} has no lyric lines: the dance follows the music only")
        for i, ln in enumerate(lines, 1):
            if ln.start >= audio_seconds:
                raise _user_error(
                    f"{where}: line {i} ({ln.text!r}) starts at {ln.start:.2f} s, after the end of the song "
                    f"({audio_seconds:.2f} s).",
                    title="Malformed lyrics",
                )
        return lines

    def _excerpt(self, audio_seconds: float, start: float | None, duration: float | None, notes: list[str]):
        start = 0.0 if start is None else float(start)
        duration = DEFAULT_SECONDS if duration is None else float(duration)
        if not math.isfinite(start) or start < 0:
            raise _user_error(f"Start must be 0 s or later, got {start:g} s.", title="Bad start time")
        if not math.isfinite(duration) or duration < MIN_SECONDS:
            raise _user_error(
                f"Duration must be at least {MIN_SECONDS:g} s, got {duration:g} s.", title="Bad duration"
            )
        if duration > self.max_seconds + 1e-6:
            raise _user_error(
                f"Duration {duration:g} s is too long: this demo generates at most {self.max_seconds:g} s "
                f"of dance per request{' on CPU' if self.max_seconds <= MAX_SECONDS_CPU else ''}. "
                "Pick a shorter duration, and a start time to choose the part of the song.",
                title="Too long",
            )
        if start > audio_seconds - MIN_SECONDS:
            raise _user_error(
                f"Start {start:g} s is at or after the end of the song ({audio_seconds:.1f} s long): "
                f"start at most {max(0.0, audio_seconds - MIN_SECONDS):.1f} s.",
                title="Bad start time",
            )
        if start + duration > audio_seconds:
            duration = audio_seconds - start
            notes.append(f"the song ends at {audio_seconds:.1f} s: generating {duration:.1f} s")
        return start, duration

    def _scheduler(self, name: str | None):
        if not name or name == DEFAULT_SCHEDULER:
            return self._model_scheduler
        if name not in self._schedulers:
            from justlmd.models.diffusion import SCHEDULERS, swap_sampler

            if name not in SCHEDULERS:
                raise _user_error(f"Unknown scheduler {name!r}: choose one of {', '.join(SCHEDULERS)}.")
            self._schedulers[name] = swap_sampler(self._model_scheduler, name)
        return self._schedulers[name]

    # ---------------------------------------------------------------------------- generation

    def generate(
        self,
        song: str | None,
        lyrics: str | None = None,
        lyrics_file: str | None = None,
        start: float | None = 0.0,
        duration: float | None = DEFAULT_SECONDS,
        steps: int = DEFAULT_STEPS,
        guidance: float | None = None,
        lyrics_guidance: float | None = None,
        seed: int = 0,
        scheduler: str | None = DEFAULT_SCHEDULER,
        body: str = "mannequin",
        beat_snap: bool = defaults.BEAT_SNAP,
        progress: gr.Progress | None = None,
        edit: dict | None = None,
    ) -> DemoResult:
        """Generate a dance for ``song`` and write video, GLB, BVH, NPZ and timeline plot.

        ``edit`` (from :meth:`edit`): ``{"npz": the current dance, "mode": one of EDIT_MODES,
        "span": (t0, t1) song seconds}``: the excerpt is the current dance's, and the pipeline
        keeps what the mode keeps of it.

        Args:
            song: audio file path (wav/mp3/ogg/flac).
            lyrics: LRC/SRT text or plain lines (spread evenly over the excerpt).
            lyrics_file: an uploaded .lrc/.srt/.txt/.json file (takes precedence over ``lyrics``).
            start, duration: the excerpt, seconds of song time (``duration`` <= ``max_seconds``).
            steps, guidance, lyrics_guidance, seed, scheduler: sampling settings (guidance None:
                the model's own default, ``LMDPipeline.sampler_settings``; its guidance interval,
                if it sets one, always applies).
            body: "mannequin" or "stick figure" (video and 3D view).
            beat_snap: re-time the dance onto the song's tracked beats (``LMDPipeline``'s
                ``beat_snap``); edits keep the current dance's timing whatever it says.
            progress: a ``gr.Progress`` (None: no progress reports).

        Raises:
            gr.Error: with a message for a person (no audio, unreadable file, too long, a
                malformed lyric line with its number, ...).
        """
        from justlmd.demo.viewer3d import motion_payload

        def report(frac: float, desc: str) -> None:
            if progress is not None:
                progress(frac, desc=desc)

        t_all = time.perf_counter()
        notes: list[str] = []
        report(0.0, "Reading the song")
        req = self._prepare_request(
            song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed, scheduler, body,
            beat_snap, edit, notes,
        )  # fmt: skip
        out = self._dance(req, report, notes)
        motion = out.motion(0)
        folder = self._request_folder()
        stem = f"dance_{_safe_stem(song)}_{req.start:.0f}s"
        self._render(req, motion, out.lyrics, folder / f"{stem}.mp4", report)
        glb, bvh, npz = self._write_downloads(req, out, motion, folder, stem, report)
        report(0.97, "Drawing the timeline")
        t = time.perf_counter()
        plot = self._timeline(req, motion, out, folder / "timeline.png")
        req.timings["plot"] = time.perf_counter() - t
        req.timings["total"] = time.perf_counter() - t_all
        self.record_pace("fast" if req.fast else "diffusion", req.timings["total"], motion.duration)
        report(1.0, "Done")
        status = self._status(req, motion, out.lyrics, notes)
        log.info("generated %s in %.1f s (%s)", folder, req.timings["total"], req.timings)
        view3d = motion_payload(motion.joints(), motion.fps)
        return DemoResult(folder / f"{stem}.mp4", glb, bvh, npz, plot, status, req.timings, notes, view3d)

    def _prepare_request(
        self, song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed, scheduler,
        body, beat_snap, edit, notes: list[str],
    ) -> _Request:  # fmt: skip
        """Step 1: every input checked and the song's span decoded, before the model runs."""
        t = time.perf_counter()
        song_path, audio_seconds = self._song_length(song)
        edit_kw: dict = {}
        if edit is not None:
            start, duration, edit_kw = self._edit_request(edit, audio_seconds, notes)
        start, duration = self._excerpt(audio_seconds, start, duration, notes)
        lines = self._read_lyrics(lyrics, lyrics_file, audio_seconds, start, duration, notes)
        ex = self._read_excerpt(song_path, lines, start, duration, notes)
        steps = _whole(steps, "Steps", 1, MAX_STEPS)
        seed = 0 if seed is None else _whole(seed, "Seed", -(2**63), 2**63 - 1)
        for name, value in (("Guidance", guidance), ("Lyrics guidance", lyrics_guidance)):
            if value is not None and (not isinstance(value, int | float) or not math.isfinite(float(value))):
                raise _user_error(f"{name} must be a number, got {value!r}.", title="Bad setting")
        if not isinstance(beat_snap, bool | np.bool_):
            raise _user_error(f"Snap to the beat must be on or off, got {beat_snap!r}.", title="Bad setting")
        body_style = BODIES.get(body, body)
        if body_style not in BODIES.values():
            raise _user_error(
                f"Figure must be one of {', '.join(BODIES)}, got {body!r}.", title="Bad setting"
            )
        fast = scheduler == FAST_SAMPLER
        if fast and self.fast_pipe is None:
            raise _user_error(
                "This demo has no distilled student: choose another sampler.", title="Bad setting"
            )
        pipe = self.fast_pipe if fast else self.pipe
        # The student runs its own steps and folded guidance: the Steps and guidance fields
        # belong to the diffusion model.
        sample_kw = (
            pipe.sampler_settings() if fast else pipe.sampler_settings(steps, guidance, lyrics_guidance)
        )
        # Edits and continuations keep the current dance's timing (see LMDPipeline.__call__).
        sample_kw["beat_snap"] = bool(beat_snap) and not edit_kw
        return _Request(
            song=song, song_path=song_path, start=start, duration=duration, excerpt=ex, seed=seed,
            scheduler=scheduler, body_style=body_style, fast=fast, pipe=pipe, sample_kw=sample_kw, edit_kw=edit_kw, timings={"read": time.perf_counter() - t},
        )  # fmt: skip

    def _dance(self, req: _Request, report, notes: list[str]):
        """Step 2: the pipeline (one request at a time per model), its warnings into ``notes``."""
        import torch

        from justlmd.pipelines import LMDWarning

        pipe, steps = req.pipe, req.sample_kw["num_inference_steps"]
        with _run_lock(pipe):
            if not req.fast:
                pipe.scheduler = self._scheduler(req.scheduler)
            t = time.perf_counter()
            step_ends: list[float] = []

            def on_step(pipe, i, timestep, kwargs):
                step_ends.append(time.perf_counter())
                report(0.05 + 0.6 * (i + 1) / steps, f"Dancing: diffusion step {i + 1}/{steps}")
                return kwargs

            report(0.03, "Analysing the music and the lyrics")
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    out = pipe(
                        req.excerpt,  # decoded and parsed once, in step 1
                        **req.sample_kw,
                        generator=torch.Generator().manual_seed(req.seed),
                        callback_on_step_end=on_step,
                        **req.edit_kw,
                    )
            except ValueError as exc:
                raise _user_error(_clean(str(exc), req.song), title="Cannot generate") from exc
            finally:
                if not req.fast:
                    pipe.scheduler = self._model_scheduler
            # What the pipeline warns about (silence, lyrics outside the excerpt) goes to the status.
            notes += [_clean(str(w.message), req.song) for w in caught if issubclass(w.category, LMDWarning)]
            t_end = time.perf_counter()
        # Steps cost the same, so step 1 (before the first callback) takes the mean of the others.
        step = (step_ends[-1] - step_ends[0]) / (len(step_ends) - 1) if len(step_ends) > 1 else 0.0
        req.timings["conditioning"] = max(0.0, step_ends[0] - step - t) if step_ends else 0.0
        req.timings["denoising"] = t_end - t - req.timings["conditioning"]
        return out

    def _request_folder(self) -> Path:
        """A new folder for this request's files (old ones pruned on the page's schedule)."""
        self.output_root.mkdir(parents=True, exist_ok=True)
        _prune_outputs(self.output_root, KEEP_OUTPUTS_SECONDS)
        return Path(tempfile.mkdtemp(prefix=time.strftime("%Y%m%d-%H%M%S-"), dir=self.output_root))

    def _render(self, req: _Request, motion, lyrics, path: Path, report) -> Path:
        """Step 3: the video, with the song's span and the captions in song time."""
        from justlmd.pipelines.export.video import render_video

        frames = motion.num_frames
        every = max(1, frames // 50)  # about 50 progress reports over the video

        def on_frame(done: int, total: int) -> None:
            if done % every == 0 or done == total:
                report(0.67 + 0.25 * done / total, f"Rendering the video: frame {done}/{total}")

        report(0.67, f"Rendering the video: frame 0/{frames}")
        t = time.perf_counter()
        video = render_video(
            path, motion, audio=(req.channels, req.sr), lyrics=lyrics, audio_offset=req.start - req.offset,
            song_start=req.start, width=self.video_size[0], height=self.video_size[1], style=req.body_style,
            progress=on_frame,
        )  # fmt: skip
        req.timings["video"] = time.perf_counter() - t
        return video

    def _write_downloads(
        self, req: _Request, out, motion, folder: Path, stem: str, report
    ) -> tuple[Path, Path, Path]:
        """Step 4: the GLB, BVH and SMPL npz (with what made it in its metadata)."""
        from justlmd.pipelines.export.bvh import write_bvh
        from justlmd.pipelines.export.gltf import write_glb
        from justlmd.pipelines.outputs import npz_metadata

        report(0.92, "Writing the 3D view and the downloads (GLB, BVH, NPZ)")
        t = time.perf_counter()
        glb = write_glb(folder / f"{stem}.glb", motion, body=req.body_style)
        bvh = write_bvh(folder / f"{stem}.bvh", motion)
        npz = folder / f"{stem}.npz"
        motion.save_npz(
            npz,
            metadata=npz_metadata(
                out, written_by="justlmd demo", audio=_display_name(req.song),
                model=self.fast_model_name if req.fast else self.model_name, seed=req.seed,
                steps=req.sample_kw["num_inference_steps"], guidance=req.sample_kw["guidance_scale"],
                lyrics_guidance=req.sample_kw["lyrics_guidance_scale"],
                guidance_interval=None if req.fast else [req.sample_kw["guidance_start"], req.sample_kw["guidance_end"]],
                scheduler=req.scheduler or DEFAULT_SCHEDULER, beat_snap=req.sample_kw["beat_snap"],
            ),
        )  # fmt: skip
        req.timings["exports"] = time.perf_counter() - t
        return glb, bvh, npz

    def _timeline(self, req: _Request, motion, out, path: Path) -> Path:
        """Step 5: the timeline of the excerpt, from the decoded span (song time = span time +
        offset) and the beats the model heard (``out.beats``): the plot shows the excerpt only."""
        return timeline_plot(
            path, req.y, req.sr, req.start, motion.duration, np.asarray(out.beats, np.float64), out.lyrics,
            motion.joints(), audio_offset=req.offset,
        )  # fmt: skip

    @staticmethod
    def _status(req: _Request, motion, lyrics, notes: list[str]) -> str:
        """The status line after a request: what was made, and where the time went."""
        tm = req.timings
        n_lines = sum(1 for ln in lyrics if ln.text.strip())
        parts = [
            f"**{motion.duration:.1f} s of dance** ({motion.num_frames} frames, song {req.start:.1f}-"
            f"{req.start + motion.duration:.1f} s), {n_lines} lyric line{'s' * (n_lines != 1)}, "
            f"{req.sample_kw['num_inference_steps']} steps, seed {req.seed}"
            f"{', snapped to the beat' if req.sample_kw['beat_snap'] else ''}",
            f"took **{_fmt_s(tm['total'])}**: music + lyrics {_fmt_s(tm['read'] + tm['conditioning'])}"
            f" · diffusion {_fmt_s(tm['denoising'])} · video {_fmt_s(tm['video'])}"
            f" · 3D + downloads {_fmt_s(tm['exports'])} · plot {_fmt_s(tm['plot'])}",
        ]
        if notes:
            parts.append("note: " + "; ".join(notes))
        return "  \n".join(parts)

    # ---------------------------------------------------------------------------- editing

    def _edit_request(self, edit: dict, audio_seconds: float, notes: list[str]) -> tuple[float, float, dict]:
        """(start, duration, pipeline keywords) for an edit of the current dance."""
        from justlmd.lmd_dataset.core.skeleton import FPS
        from justlmd.pipelines.editing import keep_joints, load_known_motion, redance

        npz, mode = edit.get("npz"), edit.get("mode")
        if not npz or not Path(npz).is_file():
            raise _user_error(
                "Generate a dance first: the edit changes the current dance.", title="Nothing to edit"
            )
        if mode not in EDIT_MODES:
            raise _user_error(
                f"Edit must be one of: {', '.join(EDIT_MODES)}; got {mode!r}.", title="Bad setting"
            )
        try:
            known = load_known_motion(npz, "the current dance")
        except ValueError as exc:
            raise _user_error(_clean(str(exc), npz), title="Cannot edit") from exc
        start = known.start if known.start is not None else 0.0
        duration = known.num_frames / FPS
        if start + duration > audio_seconds + 1.0 / FPS:
            raise _user_error(
                f"The current dance covers song {start:.1f}-{start + duration:.1f} s but this song is "
                f"{audio_seconds:.1f} s long: edit it with the song it was made for.",
                title="Cannot edit",
            )
        if mode == EDIT_MODES[0]:
            t0, t1 = edit.get("span") or (None, None)
            for name, v in (("Span start", t0), ("Span end", t1)):
                if not isinstance(v, int | float) or not math.isfinite(float(v)):
                    raise _user_error(f"{name} must be a number of seconds, got {v!r}.", title="Bad span")
            t0, t1 = float(t0), float(t1)
            end = start + duration
            if not (start - 1e-6 <= t0 and t1 <= end + 1e-6 and t1 - t0 >= 1.0 / FPS):
                raise _user_error(
                    f"The span {t0:g}-{t1:g} s must lie inside the current dance (song {start:.1f}-{end:.1f} s) "
                    "and end after it starts.",
                    title="Bad span",
                )
            if t0 - start < 1.0 / FPS and end - t1 < 1.0 / FPS:
                raise _user_error(
                    "The span covers the whole dance: press Generate dance for a new one.", title="Bad span"
                )
            mask = redance(t0 - start, t1 - start)
            notes.append(f"re-danced song {t0:.1f}-{t1:.1f} s, kept the rest")
        elif mode == EDIT_MODES[1]:
            mask = keep_joints("upper_body")
            notes.append("kept the upper body, re-danced the legs")
        else:
            mask = keep_joints("lower_body")
            notes.append("kept the legs, re-danced the upper body")
        return start, duration, {"motion": known.features, "motion_mask": mask}

    def edit(
        self,
        song: str | None,
        lyrics: str | None,
        lyrics_file: str | None,
        current,
        mode: str,
        span_start: float | None,
        span_end: float | None,
        steps: int = DEFAULT_STEPS,
        guidance: float | None = None,
        lyrics_guidance: float | None = None,
        seed: int = 1,
        scheduler: str | None = DEFAULT_SCHEDULER,
        body: str = "mannequin",
        progress: gr.Progress | None = None,
    ) -> DemoResult:
        """Edit the current dance (``current``: its downloads, the list the page shows, or its
        ``.npz``): re-dance song seconds ``[span_start, span_end]`` and keep the rest, or keep its
        upper body / its legs and re-dance the other half (``mode``, one of :data:`EDIT_MODES`),
        to the song and lyrics given now. Writes the same outputs as :meth:`generate`."""
        paths = [current] if isinstance(current, str | os.PathLike) else list(current or [])
        paths = [getattr(p, "path", None) or (p.get("path") if isinstance(p, dict) else p) for p in paths]
        npz = next((str(p) for p in paths if p and str(p).lower().endswith(".npz")), None)
        return self.generate(
            song, lyrics, lyrics_file, None, None, steps, guidance, lyrics_guidance, seed, scheduler, body,
            progress=progress, edit={"npz": npz, "mode": mode, "span": (span_start, span_end)},
        )  # fmt: skip

    def edit_stream(self, *inputs, poll_seconds: float = 0.25) -> Iterator[tuple]:
        """:meth:`edit` with the status line of :meth:`generate_stream` (same progress, same errors)."""
        yield from self._stream(self.edit, inputs, poll_seconds)

    def generate_stream(self, *inputs, poll_seconds: float = 0.25) -> Iterator[tuple]:
        """:meth:`generate` for the page and the ``/generate`` API, with the status line as the
        one place that shows the stage, the progress (diffusion steps, then video frames) and
        the last error.

        ``inputs`` are :meth:`generate`'s (song, lyrics, lyrics_file, start, duration, steps,
        guidance, lyrics_guidance, seed, scheduler, body, beat_snap). Yields (video, view3d, files, plot,
        status) tuples: ``gr.skip()`` for the media and a progress line while it runs, then the
        results. On an error it yields the error (title and message) as the status, which stays
        after the toast has gone, and then raises it as ``gr.Error`` (the toast; API clients get
        the message).
        """
        yield from self._stream(self.generate, inputs, poll_seconds)

    def _stream(self, target, inputs: tuple, poll_seconds: float) -> Iterator[tuple]:
        latest: dict[str, Any] = {"frac": 0.0, "desc": "Starting", "new": True}
        box: dict[str, Any] = {}
        wake = threading.Event()
        lock = threading.Lock()

        def progress(frac, desc=None, **_kw) -> None:
            with lock:
                latest.update(frac=float(frac), desc=desc or latest["desc"], new=True)
            wake.set()

        def work() -> None:
            try:
                box["result"] = target(*inputs, progress=progress)
            except BaseException as exc:  # handed to the generator below
                box["error"] = exc
            finally:
                release_memory()
                box["done"] = True
                wake.set()

        t0 = time.perf_counter()
        worker = threading.Thread(target=work, name="justlmd-demo-generate", daemon=True)
        worker.start()
        skip = (gr.skip(),) * 4
        shown = -1.0
        while not box.get("done"):
            wake.wait(poll_seconds)
            wake.clear()
            with lock:
                new, frac, desc = latest["new"], latest["frac"], latest["desc"]
                latest["new"] = False
            elapsed = time.perf_counter() - t0
            if (new or elapsed - shown >= 1.0) and not box.get("done"):
                shown = elapsed
                yield (*skip, progress_status(frac, desc, elapsed))
        worker.join()
        if "error" in box:
            exc = box["error"]
            if isinstance(exc, gr.Error):
                err = exc
            else:  # a bug, not the user's input: say so and keep the traceback in the log
                log.error("generation failed", exc_info=exc)
                err = gr.Error(f"Something went wrong while generating: {type(exc).__name__}: {exc}")
            yield (*skip, error_status(err))
            raise err
        yield box["result"].outputs()


# --------------------------------------------------------------------------------------------
# timeline plot


def timeline_plot(
    path: str | os.PathLike,
    audio: np.ndarray,
    sr: int,
    start: float,
    duration: float,
    beats: np.ndarray,
    lines: list[LyricLine],
    joints: np.ndarray | None = None,
    fps: float = 30.0,
    audio_offset: float = 0.0,
) -> Path:
    """A PNG of the excerpt ``[start, start + duration)`` (song time, seconds): lyric lines as
    labelled bars on top; below, the music's loudness, its beats (``beats``, seconds) and the
    dancer's mean joint speed (``joints`` (T, 24, 3) metres at ``fps``), each scaled to [0, 1].
    ``audio`` may be a span of the song starting at song time ``audio_offset`` (seconds)."""
    from matplotlib.figure import Figure  # no pyplot: thread-safe, no GUI backend

    end = start + duration
    fig = Figure(figsize=(8.0, 2.7), dpi=110)
    fig.patch.set_facecolor("white")
    ax_l, ax_m = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [1, 1.6], "hspace": 0.08})
    palette = ["#7c3aed", "#0284c7", "#db2777", "#059669", "#d97706"]
    for i, ln in enumerate(ln for ln in lines if ln.text.strip()):
        a, b = max(ln.start, start), min(ln.end, end)
        if b <= a:
            continue
        ax_l.barh(0, b - a, left=a, height=0.8, color=palette[i % len(palette)], alpha=0.85)
        # Fit the label in its bar: ~6.5 px per character at 7.5 pt over an ~800 px wide axis.
        fits = int((b - a - 0.1) / duration * 800 / 6.5)
        label = ln.text if len(ln.text) <= fits else (ln.text[: max(0, fits - 1)] + "…" if fits > 2 else "")
        ax_l.text(a + 0.08, 0, label, va="center", ha="left", fontsize=7.5, color="white", clip_on=True)
    ax_l.set_yticks([])
    ax_l.set_ylim(-0.5, 0.5)
    ax_l.set_ylabel("lyrics", fontsize=8, rotation=0, ha="right", va="center")

    # Loudness: RMS in 1/fps windows, normalised.
    mono = audio if audio.ndim == 1 else audio.mean(axis=0)
    hop = max(1, int(round(sr / fps)))
    a0, a1 = max(0, int((start - audio_offset) * sr)), max(0, int((end - audio_offset) * sr))
    seg = mono[a0:a1]
    n = len(seg) // hop
    if n > 0:
        rms = np.sqrt((seg[: n * hop].reshape(n, hop).astype(np.float64) ** 2).mean(axis=1))
        rms = rms / (rms.max() or 1.0)
        t = start + (np.arange(n) + 0.5) / fps
        ax_m.fill_between(t, 0, rms, color="#94a3b8", alpha=0.45, linewidth=0, label="loudness")
    in_view = beats[(beats >= start) & (beats < end)]
    ax_m.vlines(in_view, 0, 1.05, color="#f97316", linewidth=0.9, alpha=0.9, label="beats")
    if joints is not None and len(joints) > 2:
        speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).mean(axis=1) * fps
        k = np.ones(5) / 5  # a few frames of smoothing: frame-to-frame jitter hides the rhythm
        speed = np.convolve(np.pad(speed, 2, mode="edge"), k, mode="valid")  # no dip at the ends
        speed = speed / (speed.max() or 1.0)
        ts = start + (np.arange(len(speed)) + 1.0) / fps
        ax_m.plot(ts, speed, color="#7c3aed", linewidth=1.2, label="dancer speed")
    ax_m.set_ylim(0, 1.12)
    ax_m.set_yticks([])
    ax_m.set_xlim(start, end)
    ax_m.set_xlabel("song time (s)", fontsize=8)
    ax_m.tick_params(labelsize=7.5)
    ax_m.set_ylabel("music", fontsize=8, rotation=0, ha="right", va="center")
    fig.legend(loc="lower right", fontsize=7, ncol=3, frameon=False, bbox_to_anchor=(0.99, 0.0))
    for ax in (ax_l, ax_m):
        for side in ("top", "right", "left"):
            ax.spines[side].set_visible(False)
    fig.subplots_adjust(left=0.075, right=0.965, top=0.97, bottom=0.2)  # room for the last x label
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


# --------------------------------------------------------------------------------------------
# the UI

INTRO = """
# JustLMD: dance to music and lyrics
Give it a song and its timed lyrics: a diffusion model generates a 3D dance that moves to the beat
and acts out the words. Watch the video, orbit the dancer in 3D, and download the motion (BVH, SMPL npz, glTF).
"""

NOTE = """
**Synthetic training data.** This model is small and was trained only on **LMD-Synth**, a synthetic set
of procedurally generated songs, lyrics and dances made by this project; it has never seen human dancers, so
expect LMD-Synth's moves (steps, sways, and arm gestures for the words {keywords}), not real choreography.
It runs on {device}: at most **{cap:g} s** of dance per request (choose the part with *Start*).
"""

NOTE_REAL = """
**Real dancers, synthetic songs.** This model is small and was trained on **LMD-Synth 3**: songs and lyrics made
by this project, danced by pieces of **real AIST++ dancers** warped onto their beats (AIST++: Li et al., ICCV 2021,
CC BY 4.0), with procedural arm gestures for the words {keywords}. It moves more like a person than the
default model, but keeps the beat and acts out the words less reliably. It runs on {device}: at most **{cap:g} s**
of dance per request (choose the part with *Start*).
"""

NOTE_OTHER = """
**Model:** `{name}` (see its README for its training data). It runs on {device}: at most **{cap:g} s** of dance
per request (choose the part with *Start*).
"""


def _model_note(model: str | os.PathLike | None) -> str:
    """The page's note on what the model was trained on (from its model card)."""
    if not _trained_on_lmd_synth(model):
        return NOTE_OTHER
    readme = Path(model) / "README.md" if model else None
    if (
        readme is not None
        and readme.is_file()
        and "AIST++" in readme.read_text(encoding="utf-8", errors="replace")
    ):
        return NOTE_REAL
    return NOTE


def _trained_on_lmd_synth(model: str | os.PathLike | None) -> bool:
    """Whether a pipeline folder is (or says it is) trained on LMD-Synth: the bundled model, or a
    folder whose README.md names LMD-Synth (``justlmd train`` writes one). Unknown: True, since
    the project's models are."""
    from justlmd.pipelines.bundled import DEFAULT_MODEL

    if not model or not Path(model).is_dir():
        return True
    path = Path(model).resolve()
    readme = path / "README.md"
    if path == DEFAULT_MODEL.resolve():
        return True
    return readme.is_file() and "LMD-Synth" in readme.read_text(encoding="utf-8", errors="replace")


IDLE_STATUS = "Pick an example or upload a song, then press **Generate dance** (up to {cap:g} s of dance)."
BUSY_STATUS = "**Waiting for the model** (it serves one request at a time)…"


def _busy() -> tuple[Any, str]:
    """The button while a request of this page runs: disabled, so a second click is not lost."""
    return gr.update(interactive=False, value="Generating…"), BUSY_STATUS


def _idle() -> Any:
    return gr.update(interactive=True, value="Generate dance")


HOW_TO = """
**Try it:** click one of the example songs below, or upload your own song and its lyrics, then press
**Generate dance** ({estimate}).
"""


def build_demo(
    pipe_or_path: LMDPipeline | str | os.PathLike | None = None,
    *,
    device: str | None = None,
    max_seconds: float | None = None,
    queue_size: int = DEFAULT_QUEUE_SIZE,
    output_root: Path = OUTPUT_ROOT,
    examples_dir: Path = EXAMPLES_DIR,
    video_size: tuple[int, int] = VIDEO_SIZE,
    fast_model: LMDPipeline | str | os.PathLike | bool | None = None,
    warm_up: bool | str = True,
) -> gr.Blocks:
    """The demo as a ``gr.Blocks`` (queue set up; call ``.launch(**LAUNCH_KWARGS)``).

    Args:
        pipe_or_path: a loaded pipeline, a pipeline folder, or None (``$JUSTLMD_MODEL`` or the
            bundled model). Folders are loaded once per process (:func:`get_pipeline`).
        device: torch device for a folder (default: cuda if available, else cpu).
        max_seconds: longest excerpt per request (default 60 s on CPU, 180 s on a GPU).
        queue_size: requests allowed to wait; more get a "queue is full" error.
        output_root: parent of the per-request output folders.
        examples_dir: folder with ``examples.json`` (see ``demo/make_examples.py``).
        video_size: (width, height) of the rendered video in pixels (even numbers).
        fast_model: a distilled student (loaded, or its folder) offered as the sampler
            :data:`FAST_SAMPLER` and selected by default; None: the bundled student when the
            model is a bundled teacher (the default, or the real-dancer model); True: that, or
            the default's student for any other model; False: none.
        warm_up: True: models loaded from folders are warmed up before this returns;
            ``"background"``: the page is built at once and a thread warms the models up and
            times one short request (:meth:`DanceDemo.calibrate`) for the page's time estimate,
            holding each model's lock so early requests wait for it; False: neither.

    The generate event is exposed to ``gradio_client`` as ``api_name="/generate"`` with inputs
    (song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed,
    scheduler, body, beat_snap) and outputs (video, 3D view payload text (``justlmd.demo.viewer3d``), [bvh, npz,
    glb], timeline png, status markdown);
    it streams the status line (stage and progress) while it runs
    (:meth:`DanceDemo.generate_stream`). On the page the button is disabled until it ends.
    """
    from justlmd.lmd_dataset.core.keywords import KEYWORDS

    runner, model_path, model_name = _make_runner(pipe_or_path, device, max_seconds, output_root, video_size,
                                                  fast_model, warm_up)  # fmt: skip
    on_gpu, cap = runner.pipe.device.type == "cuda", runner.max_seconds
    keywords = ", ".join(f"*{k}*" for k in KEYWORDS)
    # delete_cache: gradio's copies of the outputs (and the uploads) go on the page's schedule too.
    with gr.Blocks(
        title="JustLMD: dance to music and lyrics",
        analytics_enabled=False,
        delete_cache=(PRUNE_EVERY_SECONDS, int(KEEP_OUTPUTS_SECONDS)),
    ) as demo:
        with gr.Column(elem_id="jl-header"):
            gr.Markdown(INTRO)
            gr.Markdown(
                _model_note(model_path).format(
                    device="a GPU" if on_gpu else "CPU", cap=cap, keywords=keywords, name=model_name
                ),
                elem_id="jl-note",
            )
        with gr.Row(equal_height=False):
            with gr.Column(scale=5, min_width=340):
                ui = _request_panel(runner, load_examples(examples_dir))
            with gr.Column(scale=7, min_width=420):
                ui.update(_result_panel())
        gr.Markdown(
            f"Model: `{model_name}` · JustLMD toolkit · outputs are kept for about "
            f"{_keep_text(KEEP_OUTPUTS_SECONDS)}, then deleted.",
            elem_id="jl-footer",
        )

        _wire_events(demo, ui, runner)
    demo.queue(default_concurrency_limit=1, max_size=queue_size)
    demo.runner = runner  # the logic behind the UI, for tests and scripts
    if warm_up == "background":
        demo.warm_up_thread = threading.Thread(
            target=_warm_up_demo, args=(runner,), name="justlmd-warm-up", daemon=True
        )
        demo.warm_up_thread.start()
    return demo


def _make_runner(pipe_or_path, device, max_seconds, output_root, video_size, fast_model, warm_up):
    """``(runner, model folder or None, model name)``: the models loaded (see :func:`build_demo`)
    and torch's threads set to the model's choice."""
    from justlmd.pipelines.pipeline_lmd import LMDPipeline

    if isinstance(pipe_or_path, LMDPipeline):
        model_path = getattr(pipe_or_path, "name_or_path", None)
        pipe, model_name = pipe_or_path, model_path or "in-memory pipeline"
    else:
        path = resolve_model_path(pipe_or_path)
        pipe, model_name, model_path = get_pipeline(path, device, warm_up is True), path.name, path
    on_gpu = pipe.device.type == "cuda"
    # One process-wide thread count: requests overlap (DANCE_CONCURRENCY), one dancing while
    # another's video is drawn, so each gets its share of the cores, and per-call changes of
    # torch's setting (the pipeline's "auto") would race between them.
    if pipe.device.type == "cpu":
        import torch

        from justlmd.pipelines.threads import cpu_count

        torch.set_num_threads(max(1, cpu_count() // DANCE_CONCURRENCY))
        pipe.num_threads = None
    cap = float(max_seconds) if max_seconds is not None else (MAX_SECONDS_GPU if on_gpu else MAX_SECONDS_CPU)
    fast_pipe = _fast_pipeline(fast_model, model_path, device, warm_up is True)
    if fast_pipe is not None and fast_pipe.device.type == "cpu":
        fast_pipe.num_threads = None  # the process-wide share set above, as for the diffusion model
    runner = DanceDemo(
        pipe, max_seconds=cap, output_root=output_root, model_name=str(model_name), video_size=video_size,
        fast_pipe=fast_pipe,
    )  # fmt: skip
    return runner, model_path, model_name


def _advanced_settings(runner: DanceDemo) -> dict[str, Any]:
    """The *Advanced* accordion: steps, guidance, seed, sampler, figure and beat snapping."""
    from justlmd.models.diffusion import SCHEDULERS

    fast_pipe = runner.fast_pipe
    own = runner.pipe.sampler_settings()  # the diffusion model's defaults (its folder's, if it sets them)
    with gr.Accordion("Advanced", open=False):
        steps = gr.Number(
            value=own["num_inference_steps"], precision=0, label="Diffusion steps",
            info=f"1 to {MAX_STEPS}; fewer = faster, rougher", elem_id="jl-steps",
        )  # fmt: skip
        with gr.Row():
            guidance = gr.Slider(
                0.0, 6.0, value=own["guidance_scale"], step=0.1, label="Guidance", info="music + lyrics"
            )
            lyrics_guidance = gr.Slider(
                0.0,
                4.0,
                value=own["lyrics_guidance_scale"],
                step=0.1,
                label="Lyrics guidance",
                info="extra push to the words",
            )
        with gr.Row():
            seed = gr.Number(value=0, precision=0, label="Seed")
            scheduler = gr.Dropdown(
                ([FAST_SAMPLER] if fast_pipe is not None else []) + [DEFAULT_SCHEDULER, *SCHEDULERS],
                value=FAST_SAMPLER if fast_pipe is not None else DEFAULT_SCHEDULER,
                label="Sampler",
                info=(
                    f"'{FAST_SAMPLER}': {fast_pipe.sampler_settings()['num_inference_steps']} steps, "
                    "guidance built in (Steps and guidance above apply to the others)"
                    if fast_pipe is not None
                    else None
                ),
                elem_id="jl-sampler",
            )
        with gr.Row():
            body = gr.Radio(list(BODIES), value="mannequin", label="Figure")
            beat_snap = gr.Checkbox(
                value=defaults.BEAT_SNAP, label="Snap to the beat", elem_id="jl-beat-snap",
                info="re-time the moves onto the beats heard in the song (not for edits)",
            )  # fmt: skip
    return dict(steps=steps, guidance=guidance, lyrics_guidance=lyrics_guidance, seed=seed, scheduler=scheduler,
                body=body, beat_snap=beat_snap)  # fmt: skip


def _request_panel(runner: DanceDemo, examples: list[dict]) -> dict[str, Any]:
    """The left column: song, lyrics, excerpt, settings, the button, the status and the edit
    controls; returns its components by name."""
    cap = runner.max_seconds
    on_gpu = runner.pipe.device.type == "cuda"
    how_to = gr.Markdown(HOW_TO.format(estimate=runner.time_estimate()), elem_id="jl-howto")
    song = gr.Audio(
        sources=["upload", "microphone"], type="filepath", label="Song (wav, mp3, ogg, flac)",
        elem_id="jl-song",
    )  # fmt: skip
    with gr.Tabs():
        with gr.Tab("Lyrics"):
            lyrics = gr.Textbox(
                show_label=False,
                lines=6,
                max_lines=14,
                placeholder="[00:02.25] wave your hand now\n[00:06.12] move it left yeah\n...",
                info="One line per row as [mm:ss.xx] words (LRC). Lines without times are "
                "spread evenly over the excerpt. Leave empty to dance to the music only.",
                elem_id="jl-lyrics",
            )
        with gr.Tab("Lyrics file"):
            lyrics_file = gr.File(
                label="An .lrc, .srt or .txt file (used instead of the text box)",
                file_types=list(LYRICS_TYPES), type="filepath", elem_id="jl-lyrics-file",
            )  # fmt: skip
    # Plain number boxes, no min/max: a value out of range is refused with a message that
    # states the limits, instead of being clamped without a word (a slider would).
    with gr.Row():
        start = gr.Number(
            value=0.0, label="Start (s)", info="where in the song (0 s or later)", precision=1,
            min_width=110, scale=1, elem_id="jl-start",
        )  # fmt: skip
        duration = gr.Number(
            value=min(DEFAULT_SECONDS, cap), label="Duration (s)",
            info=f"{MIN_SECONDS:g} to {cap:g} s of dance per request on {'GPU' if on_gpu else 'CPU'}",
            elem_id="jl-duration", scale=2,
        )  # fmt: skip
    advanced = _advanced_settings(runner)
    button = gr.Button("Generate dance", variant="primary", elem_id="jl-generate")
    # The one place for the stage, the progress and the last error, next to the button.
    status = gr.Markdown(IDLE_STATUS.format(cap=cap), elem_id="jl-status")
    with gr.Accordion("Edit this dance", open=False, elem_id="jl-edit"):
        gr.Markdown(
            "Change the current dance (the last one generated or edited) with the song and "
            "lyrics above: re-dance a time span and keep the rest, or keep half of the body."
        )
        edit_mode = gr.Radio(list(EDIT_MODES), value=EDIT_MODES[0], label="Edit", elem_id="jl-edit-mode")
        with gr.Row():
            edit_start = gr.Number(value=0.0, label="Span from (s, song time)", elem_id="jl-edit-start")
            edit_end = gr.Number(value=4.0, label="Span to (s)", elem_id="jl-edit-end")
            edit_seed = gr.Number(value=1, precision=0, label="Seed of the edit", elem_id="jl-edit-seed")
        edit_button = gr.Button("Edit dance", variant="secondary", elem_id="jl-edit-button")
    if examples:
        gr.Examples(
            examples=[[e["audio"], e["lrc"], None, 0.0, min(DEFAULT_SECONDS, cap)] for e in examples],
            inputs=[song, lyrics, lyrics_file, start, duration],
            example_labels=[e["label"] for e in examples],
            label="Examples: synthetic (LMD-Synth) songs with their lyrics",
            cache_examples=False,
            elem_id="jl-examples",
        )
    return dict(how_to=how_to, song=song, lyrics=lyrics, lyrics_file=lyrics_file, start=start, duration=duration,
                **advanced, button=button, status=status, edit_mode=edit_mode, edit_start=edit_start,
                edit_end=edit_end, edit_seed=edit_seed, edit_button=edit_button)  # fmt: skip


def _result_panel() -> dict[str, Any]:
    """The right column: video, 3D view, downloads and timeline; returns them by name."""
    from justlmd.demo.viewer3d import VIEWER_CSS, VIEWER_JS, VIEWER_TEMPLATE

    video = gr.Video(label="Dance video (with music and lyric captions)", autoplay=True,
                     height=400, elem_id="jl-video", interactive=False)  # fmt: skip
    with gr.Row():
        model3d = gr.HTML(
            "", html_template=VIEWER_TEMPLATE, css_template=VIEWER_CSS, js_on_load=VIEWER_JS,
            elem_id="jl-model3d", min_height=330, padding=False,
        )  # fmt: skip
        files = gr.File(label="Downloads: BVH, SMPL npz, glTF", file_count="multiple",
                        interactive=False, elem_id="jl-files")  # fmt: skip
    plot = gr.Image(label="Timeline: lyric lines, beats, loudness and the dancer's speed",
                    type="filepath", interactive=False, elem_id="jl-timeline")  # fmt: skip
    return dict(video=video, model3d=model3d, files=files, plot=plot)


def _wire_events(demo: gr.Blocks, ui: dict[str, Any], runner: DanceDemo) -> None:
    """Generate and edit (streamed, two in flight), the button states, the page-load estimate."""
    names = ("song", "lyrics", "lyrics_file", "start", "duration", "steps", "guidance", "lyrics_guidance", "seed",
             "scheduler", "body", "beat_snap", "button", "status", "edit_mode", "edit_start", "edit_end", "edit_seed",
             "edit_button", "video", "model3d", "files", "plot", "how_to")  # fmt: skip
    (song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed, scheduler, body, beat_snap,
     button, status, edit_mode, edit_start, edit_end, edit_seed, edit_button, video, model3d, files, plot,
     how_to) = (ui[n] for n in names)  # fmt: skip

    def generate(
        song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed, scheduler, body,
        beat_snap=defaults.BEAT_SNAP,
    ):  # fmt: skip
        yield from runner.generate_stream(
            song, lyrics, lyrics_file, start, duration, steps, guidance, lyrics_guidance, seed, scheduler, body,
            beat_snap,
        )  # fmt: skip

    # click -> the button is disabled and the status says the request waits -> the generation
    # streams its progress into the status -> the button is enabled again (also after an error).
    busy = button.click(
        _busy, None, [button, status], queue=False, api_visibility="private", show_progress="hidden"
    )
    run = busy.then(
        generate,
        inputs=[
            song,
            lyrics,
            lyrics_file,
            start,
            duration,
            steps,
            guidance,
            lyrics_guidance,
            seed,
            scheduler,
            body,
            beat_snap,
        ],
        outputs=[video, model3d, files, plot, status],
        api_name="generate",
        concurrency_limit=DANCE_CONCURRENCY,
        concurrency_id="dance",
        show_progress="hidden",
    )
    # The page (gradio 6.33) did not run the .then() after a failed generation: a failure
    # gets its own listener, or the button would stay disabled after an error.
    for after in (run.then, run.failure):
        after(_idle, None, [button], queue=False, api_visibility="private", show_progress="hidden")

    def edit(
        song, lyrics, lyrics_file, current, mode, t0, t1, steps, guidance, lyrics_guidance, seed, scheduler, body,
    ):  # fmt: skip
        yield from runner.edit_stream(
            song, lyrics, lyrics_file, current, mode, t0, t1, steps, guidance, lyrics_guidance, seed, scheduler, body,
        )  # fmt: skip

    edit_busy = edit_button.click(
        lambda: (gr.update(interactive=False, value="Editing…"), BUSY_STATUS), None, [edit_button, status],
        queue=False, api_visibility="private", show_progress="hidden",
    )  # fmt: skip
    edit_run = edit_busy.then(
        edit,
        inputs=[song, lyrics, lyrics_file, files, edit_mode, edit_start, edit_end, steps, guidance,
                lyrics_guidance, edit_seed, scheduler, body],
        outputs=[video, model3d, files, plot, status],
        api_name="edit",
        concurrency_limit=DANCE_CONCURRENCY,
        concurrency_id="dance",
        show_progress="hidden",
    )  # fmt: skip
    for after in (edit_run.then, edit_run.failure):
        after(
            lambda: gr.update(interactive=True, value="Edit dance"), None, [edit_button], queue=False,
            api_visibility="private", show_progress="hidden",
        )  # fmt: skip
    # Each page load shows the latest measured pace (start-up calibration, then requests).
    demo.load(
        lambda: HOW_TO.format(estimate=runner.time_estimate()), None, how_to, queue=False,
        api_visibility="private", show_progress="hidden",
    )  # fmt: skip


def _warm_up_demo(runner: DanceDemo) -> None:
    """The start-up work left for after the page is up: warm-up runs, then one timed request."""
    t0 = time.perf_counter()
    try:
        for pipe in (runner.pipe, runner.fast_pipe):
            if pipe is not None:
                warm_up_pipeline(pipe)
        t = time.perf_counter()
        runner.calibrate()
        say(f"timed two short requests in {time.perf_counter() - t:.1f} s: {runner.time_estimate()}")
        say(f"ready ({time.perf_counter() - t0:.1f} s of warm-up after the page came up)")
    except Exception:  # the page stays up; the first request pays the warm-up instead
        log.exception("warm-up failed")
        say("warm-up failed (see the log); the first request will be slower")


def launch_demo(
    model: str | os.PathLike | None = None,
    host: str | None = None,
    port: int | None = None,
    share: bool = False,
    device: str | None = None,
    queue_size: int = DEFAULT_QUEUE_SIZE,
    max_seconds: float | None = None,
    fast_model: str | os.PathLike | bool | None = None,
) -> None:
    """Load the model, build the demo and serve it until interrupted (``justlmd demo``).

    ``host`` None: ``$GRADIO_SERVER_NAME`` or 127.0.0.1 (gradio's rule; a Space sets 0.0.0.0).
    ``share`` asks gradio for a public link, the one thing here that uses the network.
    """
    t0 = time.perf_counter()
    path = resolve_model_path(model)
    say(f"loading {path} ...")
    demo = build_demo(
        path, device=device, queue_size=queue_size, max_seconds=max_seconds, fast_model=fast_model,
        warm_up="background",
    )  # fmt: skip
    say(f"page built in {time.perf_counter() - t0:.1f} s; serving it while the models warm up")
    threading.Thread(
        target=_prune_forever, args=(demo.runner.output_root, KEEP_OUTPUTS_SECONDS, PRUNE_EVERY_SECONDS),
        name="justlmd-prune", daemon=True,
    ).start()  # fmt: skip
    demo.launch(server_name=host, server_port=port, share=share, **LAUNCH_KWARGS)


if __name__ == "__main__":
    # ``python demo/app.py``: the demo with the defaults the environment gives ($JUSTLMD_MODEL,
    # $GRADIO_SERVER_NAME, $GRADIO_SERVER_PORT). Options live in ``python -m justlmd.demo.cli``
    # (``justlmd demo``), which imports this module; this one never imports it back.
    if len(sys.argv) > 1:
        sys.exit(
            "demo/app.py takes no options (it reads $JUSTLMD_MODEL, $GRADIO_SERVER_NAME, "
            "$GRADIO_SERVER_PORT); use `python -m justlmd.demo.cli --help` or `justlmd demo --help`"
        )
    launch_demo()
