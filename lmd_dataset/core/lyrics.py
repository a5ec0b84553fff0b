"""Timed lyrics: LRC / SRT / JSON readers, an LRC writer, frame alignment and the release's
``sliced.json`` grouping rule.

All times are in **seconds** on the audio's clock (``float``). A :class:`LyricLine` covers the
half-open interval ``[start, end)``; its optional ``words`` carry word-level timing from enhanced
LRC (``<mm:ss.xx>`` stamps), SRT/JSON never infer words.

Conventions shared by every reader (one source of truth for the whole project):

- Lines are returned sorted by ``start`` (stable, so equal starts keep file order).
- When a format does not give an end (LRC, JSON entries without ``end``), a line ends where the
  next line with a *later* start begins; the last line ends :data:`DEFAULT_LAST_LINE_SECONDS`
  after its start, clipped to ``duration`` when the audio's duration is known.
- A timed line with empty text (``[01:00.887]`` alone in an LRC) is kept: it marks the end of
  the previous line / a silence and is part of the release's ``sliced.json`` rule.
  :func:`frame_line_index` treats it as "no lyric".
- Validation: every time finite, ``start >= 0``, ``end > start`` and, with a ``duration``,
  ``start < duration``. Errors are :class:`LyricsFormatError` naming the source and line.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_LAST_LINE_SECONDS",
    "LyricWord",
    "LyricLine",
    "LyricsFormatError",
    "parse_timestamp",
    "format_timestamp",
    "parse_lrc",
    "parse_srt",
    "parse_json_lyrics",
    "read_lyrics",
    "lyrics_from_any",
    "validate_lines",
    "format_lrc",
    "write_lrc",
    "frame_line_index",
    "group_lines",
    "sliced_groups",
    "shift_lines",
    "window_lines",
]

#: Length given to the last line of an LRC file (which has no next line to end it), seconds.
DEFAULT_LAST_LINE_SECONDS = 4.0

# Times closer than this are the same instant (LRC stores milliseconds at best).
_EPS = 5e-4


@dataclass
class LyricWord:
    """One timed word (or syllable) of a line; ``start``/``end`` in seconds."""

    text: str
    start: float
    end: float

    def to_dict(self) -> dict[str, Any]:
        return {"text": self.text, "start": float(self.start), "end": float(self.end)}


@dataclass
class LyricLine:
    """One lyric line sung over ``[start, end)`` seconds; ``words`` only from enhanced LRC / JSON."""

    text: str
    start: float
    end: float
    words: list[LyricWord] | None = field(default=None)

    def to_dict(self) -> dict[str, Any]:
        """``{text, start, end, words}`` with ``words`` a list of dicts or None (JSON-safe)."""
        return {
            "text": self.text,
            "start": float(self.start),
            "end": float(self.end),
            "words": None if self.words is None else [w.to_dict() for w in self.words],
        }


class LyricsFormatError(ValueError):
    """Malformed or invalid timed lyrics.

    The message reads ``"<source>, line <n>: <problem>: '<offending text>'"``; the pieces are
    kept as ``source`` (a file path or ``"<string>"``), ``line`` (1-based, or None) and ``text``.
    """

    def __init__(
        self, message: str, source: str = "<string>", line: int | None = None, text: str | None = None
    ):
        self.source = str(source)
        self.line = line
        self.text = text
        self.problem = message
        where = self.source if line is None else f"{self.source}, line {line}"
        full = f"{where}: {message}"
        if text is not None:
            full += f": {text!r}"
        super().__init__(full)


# ----------------------------------------------------------------------------------------------
# Timestamps

# mm:ss, mm:ss.x, mm:ss.xx, mm:ss.xxx and the older mm:ss:xx (centiseconds after a colon).
_STAMP_RE = re.compile(r"^\s*(\d+)\s*:\s*(\d{1,2})(?:\s*[.:]\s*(\d+))?\s*$")


def parse_timestamp(stamp: str) -> float:
    """``"mm:ss.xxx"`` (also ``mm:ss``, 1–3+ decimals, ``mm:ss:xx``) -> seconds. ValueError if malformed."""
    m = _STAMP_RE.match(stamp)
    if m is None:
        raise ValueError(f"not a [mm:ss.xx] timestamp: {stamp!r}")
    minutes, seconds, frac = m.group(1), m.group(2), m.group(3)
    if int(seconds) >= 60:
        raise ValueError(f"seconds must be below 60 in timestamp {stamp!r}")
    value = int(minutes) * 60 + int(seconds)
    if frac:
        value += int(frac) / 10 ** len(frac)
    return float(value)


def format_timestamp(seconds: float) -> str:
    """Seconds -> ``"mm:ss.xxx"`` (millisecond precision, the release's key format)."""
    if not math.isfinite(seconds) or seconds < 0:
        raise ValueError(f"cannot format time {seconds!r} s as an LRC timestamp (must be finite and >= 0)")
    ms = int(round(seconds * 1000))
    return f"{ms // 60000:02d}:{(ms // 1000) % 60:02d}.{ms % 1000:03d}"


# ----------------------------------------------------------------------------------------------
# LRC

_LEADING_TAG_RE = re.compile(r"^\s*\[([^\[\]]*)\]")
_META_RE = re.compile(r"^\s*([A-Za-z#][A-Za-z0-9_#-]*)\s*:(.*)$", re.S)
# Anything that starts like a time ("12:", " 1:") is a stamp and must parse; "[Chorus]" is not.
_STAMPISH_RE = re.compile(r"^\s*[+-]?\d+\s*[:.]")
# Only time-like <...> are word stamps, so "<3" or "<b>" in a lyric stay text.
_WORD_STAMP_RE = re.compile(r"<(\s*[+-]?\d+\s*:[^<>]*)>")
_LINE_BREAK_RE = re.compile(r"\r\n|\r|\n")


def _split_lines(text: str) -> list[str]:
    # Only real line breaks: str.splitlines() would also split on U+2028, \x1c, ... inside lyrics.
    if text.startswith("\ufeff"):
        text = text[1:]
    return _LINE_BREAK_RE.split(text)


@dataclass
class _RawLine:
    line: LyricLine
    lineno: int
    raw: str
    explicit_end: bool


def _parse_enhanced(body: str, line_start: float, source: str, lineno: int, raw: str):
    """Body of an LRC line -> (text, words or None, explicit end or None).

    Enhanced LRC puts ``<mm:ss.xx>`` before each word. A stamp with no text after it (before the
    next stamp or at the end of the line) ends the previous word; a trailing one also ends the
    line. Text before the first stamp is a word starting at the line's stamp.
    """
    pieces = _WORD_STAMP_RE.split(body)
    if len(pieces) == 1:
        return body.strip(), None, None
    lead, rest = pieces[0], pieces[1:]
    segments: list[tuple[float, str]] = []
    for i in range(0, len(rest), 2):
        stamp, after = rest[i], rest[i + 1]
        try:
            t = parse_timestamp(stamp)
        except ValueError as exc:
            raise LyricsFormatError(
                f"malformed word timestamp <{stamp}> ({exc})", source, lineno, raw
            ) from None
        segments.append((t, after))
    explicit_end = segments[-1][0] if not segments[-1][1].strip() else None
    starts: list[tuple[float, str]] = []
    if lead.strip():
        starts.append((line_start, lead.strip()))
    starts += [(t, s.strip()) for t, s in segments if s.strip()]
    text = re.sub(r"\s+", " ", _WORD_STAMP_RE.sub(" ", body)).strip()
    if not starts or (len(starts) == 1 and lead.strip() and len(segments) == 1):
        # "text <end>" only: an explicit line end, no word timing.
        return text, None, explicit_end
    stamp_times = [line_start] if lead.strip() else []
    stamp_times += [t for t, _ in segments]
    words: list[LyricWord] = []
    for w_start, w_text in starts:
        later = [t for t in stamp_times if t > w_start + _EPS]
        w_end = later[0] if later else math.nan  # nan: ends with the line, filled in later
        words.append(LyricWord(w_text, w_start, w_end))
    for a, b in zip(words, words[1:]):
        if b.start < a.start - _EPS:
            raise LyricsFormatError(
                f"word stamps go backwards ({format_timestamp(b.start)} after {format_timestamp(a.start)})",
                source,
                lineno,
                raw,
            )
    return text, words, explicit_end


def _finish_lines(
    items: list[_RawLine],
    source: str,
    duration: float | None,
    last_line_seconds: float,
    sort: bool = True,
) -> list[LyricLine]:
    """Infer missing ends (next later start / default / duration clip), validate, sort."""
    for it in items:
        # Checked first so a line past the audio is reported as such, not as "end <= start".
        if duration is not None and math.isfinite(it.line.start) and it.line.start >= duration:
            raise LyricsFormatError(
                f"start {it.line.start:.3f} s is at or beyond the audio's duration {duration:.3f} s",
                source,
                it.lineno,
                it.raw,
            )
    file_order = list(items)
    items = sorted(items, key=lambda it: it.line.start)
    starts = [it.line.start for it in items]
    for i, it in enumerate(items):
        line = it.line
        if not it.explicit_end:
            nxt = next((s for s in starts[i + 1 :] if s > line.start + _EPS), None)
            end = nxt if nxt is not None else line.start + last_line_seconds
            if nxt is None and duration is not None:
                end = min(end, float(duration))
            line.end = end
        if duration is not None:
            line.end = min(line.end, float(duration))
        if line.words:
            for w in line.words:
                if math.isnan(w.end) or w.end > line.end:
                    w.end = line.end
    for it in file_order:
        _validate_one(it.line, duration, source, it.lineno, it.raw)
    return [it.line for it in (items if sort else file_order)]


def parse_lrc(
    text: str,
    source: str = "<string>",
    duration: float | None = None,
    last_line_seconds: float = DEFAULT_LAST_LINE_SECONDS,
    sort: bool = True,
) -> list[LyricLine]:
    """Parse LRC text into lines sorted by start (seconds).

    Handles several stamps on one line (``[00:12.00][00:40.00] text``), ``[offset:±ms]`` (LRC
    convention: a positive offset shows lyrics earlier, so ``time = stamp - offset/1000``),
    metadata tags (``[ar:]``, ``[ti:]``, ``[al:]``, ``[by:]``, ``[length:]``, any ``[key:value]``)
    which are ignored, enhanced word stamps ``<mm:ss.xx>`` (-> ``words``; a trailing stamp with no
    word after it is the line's end), blank lines, stray spaces, a BOM, CRLF, and stamps with
    1–3 decimals or ``mm:ss:xx``. Text is stripped at both ends but kept as is inside (the
    release's ``sliced.json`` keeps double spaces); enhanced lines are joined with single spaces.

    Args:
        text: the LRC content.
        source: file path or ``"<string>"``, used in error messages.
        duration: audio length in seconds, if known: clips the last line and validates starts.
        last_line_seconds: length of the last line when nothing ends it.
        sort: False keeps file order (a line with several stamps gives its copies in stamp order);
            ends are the same either way. Only :func:`sliced_groups` needs this: the release
            grouped lines in file order.

    Raises:
        LyricsFormatError: a line without a timestamp, a malformed stamp or offset, negative
            times after the offset, ``start >= duration``; the message names source and line.
    """
    pending, offset_ms = _lrc_stamped_lines(text, source)
    items = _lrc_items(pending, offset_ms, source)
    return _finish_lines(items, source, duration, last_line_seconds, sort)


def _lrc_stamped_lines(text: str, source: str) -> tuple[list[tuple[list[float], str, int, str]], float]:
    """LRC text -> ``([(stamps, text after them, line number, raw line)], [offset:] ms)``;
    metadata tags skipped, every stamp and tag checked."""
    pending: list[tuple[list[float], str, int, str]] = []
    offset_ms = 0.0
    for lineno, raw in enumerate(_split_lines(text), start=1):
        if not raw.strip():
            continue
        rest = raw
        stamps: list[float] = []
        is_meta = False
        while (m := _LEADING_TAG_RE.match(rest)) is not None:
            tag = m.group(1)
            if _STAMPISH_RE.match(tag):
                try:
                    stamps.append(parse_timestamp(tag))
                except ValueError as exc:
                    raise LyricsFormatError(
                        f"malformed timestamp [{tag}] ({exc})", source, lineno, raw
                    ) from None
                rest = rest[m.end() :]
                continue
            if stamps:
                break  # "[00:10.00] [Chorus] ...": a bracket after the stamps is lyric text
            meta = _META_RE.match(tag)
            if meta is None:
                raise LyricsFormatError(
                    f"malformed tag [{tag}]: expected a [mm:ss.xx] timestamp or a [key:value] tag",
                    source,
                    lineno,
                    raw,
                )
            if meta.group(1).lower() == "offset":
                try:
                    offset_ms = float(meta.group(2).strip())
                except ValueError:
                    offset_ms = math.nan
                if not math.isfinite(offset_ms):
                    raise LyricsFormatError(
                        "malformed [offset:] tag, expected signed milliseconds like [offset:+250]",
                        source,
                        lineno,
                        raw,
                    )
            is_meta = True  # [ar:], [ti:], [al:], [by:], [length:], ...: not lyrics
            break
        if is_meta:
            continue
        if not stamps:
            raise LyricsFormatError(
                "expected a line starting with a [mm:ss.xx] timestamp", source, lineno, raw
            )
        pending.append((stamps, rest, lineno, raw))

    return pending, offset_ms


def _lrc_items(pending: list, offset_ms: float, source: str) -> list[_RawLine]:
    """One line per stamp, on the audio's clock (``time = stamp - offset / 1000``), with its
    enhanced word stamps."""
    shift = -offset_ms / 1000.0
    items: list[_RawLine] = []
    for stamps, body, lineno, raw in pending:
        first = stamps[0]
        line_text, words, explicit_end = _parse_enhanced(body, first, source, lineno, raw)
        for stamp in stamps:
            # Word stamps are absolute for the first occurrence; repeats keep the same rhythm.
            d = stamp - first + shift
            start = stamp + shift
            if start < -_EPS:
                raise LyricsFormatError(
                    f"time {start:.3f} s is negative after applying [offset:{offset_ms:+g}]",
                    source,
                    lineno,
                    raw,
                )
            start = max(start, 0.0)
            ws = (
                None
                if words is None
                else [LyricWord(w.text, max(w.start + d, 0.0), w.end + d) for w in words]
            )
            end = explicit_end + d if explicit_end is not None else math.nan
            items.append(
                _RawLine(LyricLine(line_text, start, end, ws), lineno, raw, explicit_end is not None)
            )
    return items


# ----------------------------------------------------------------------------------------------
# SRT

_SRT_TIME = r"(\d+):(\d{1,2}):(\d{1,2})(?:[,.](\d{1,3}))?"
_SRT_CUE_RE = re.compile(rf"^\s*{_SRT_TIME}\s*-->\s*{_SRT_TIME}(?:\s+.*)?$")
_SRT_TAG_RE = re.compile(r"</?(?:i|b|u|font)(?:\s[^>]*)?>|\{\\[^}]*\}", re.I)


def _srt_seconds(h: str, m: str, s: str, ms: str | None) -> float:
    if int(m) >= 60 or int(s) >= 60:
        raise ValueError("minutes and seconds must be below 60")
    frac = int(ms) / 10 ** len(ms) if ms else 0.0
    return int(h) * 3600 + int(m) * 60 + int(s) + frac


def parse_srt(text: str, source: str = "<string>", duration: float | None = None) -> list[LyricLine]:
    """Parse SubRip subtitles (``HH:MM:SS,mmm --> HH:MM:SS,mmm`` cues) into lines sorted by start.

    A cue's text lines are joined with one space; simple formatting tags (``<i>``, ``{\\an8}``)
    are removed. The cue number line is optional. Ends come from the file.
    """
    lines = _split_lines(text)
    items: list[_RawLine] = []
    i = 0
    n = len(lines)
    while i < n:
        if not lines[i].strip():
            i += 1
            continue
        lineno = i + 1
        if lines[i].strip().isdigit() and i + 1 < n and lines[i + 1].strip():
            i += 1
            lineno = i + 1
        cue = lines[i]
        m = _SRT_CUE_RE.match(cue)
        if m is None:
            raise LyricsFormatError(
                "expected an SRT cue time line 'HH:MM:SS,mmm --> HH:MM:SS,mmm'", source, lineno, cue
            )
        try:
            start = _srt_seconds(*m.group(1, 2, 3, 4))
            end = _srt_seconds(*m.group(5, 6, 7, 8))
        except ValueError as exc:
            raise LyricsFormatError(f"malformed SRT time ({exc})", source, lineno, cue) from None
        i += 1
        body: list[str] = []
        while i < n and lines[i].strip():
            body.append(lines[i].strip())
            i += 1
        cue_text = _SRT_TAG_RE.sub("", " ".join(body)).strip()
        items.append(_RawLine(LyricLine(cue_text, start, end), lineno, cue, True))
    return _finish_lines(items, source, duration, DEFAULT_LAST_LINE_SECONDS)


# ----------------------------------------------------------------------------------------------
# JSON


def _as_time(value: Any, what: str, source: str, entry: int, shown: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise LyricsFormatError(f"{what} must be a number of seconds", source, entry, shown)
    if isinstance(value, str):
        try:
            return float(value) if _STAMP_RE.match(value) is None else parse_timestamp(value)
        except ValueError:
            raise LyricsFormatError(f"{what} is not a time", source, entry, shown) from None
    return float(value)


def _entries_to_lines(
    entries: Sequence[Any], source: str, duration: float | None, what: str = "entry"
) -> list[LyricLine]:
    """List of dicts ``{text, start, end?, words?}`` or tuples ``(text, start[, end])`` -> lines.

    ``line`` in errors is the 1-based position in the list.
    """
    items: list[_RawLine] = []
    for k, entry in enumerate(entries, start=1):
        shown = repr(entry)[:200]
        words = None
        if isinstance(entry, LyricLine):
            text, start, end = entry.text, entry.start, entry.end
            words = None if entry.words is None else [replace(w) for w in entry.words]
        elif isinstance(entry, dict):
            missing = [key for key in ("text", "start") if key not in entry]
            if missing:
                raise LyricsFormatError(
                    f"{what} is missing the field(s) {missing} (expected {{text, start, end}})",
                    source,
                    k,
                    shown,
                )
            text, start, end = entry["text"], entry["start"], entry.get("end")
            raw_words = entry.get("words")
            if raw_words is not None:
                if not isinstance(raw_words, (list, tuple)):
                    raise LyricsFormatError("field 'words' must be a list", source, k, shown)
                words = []
                for w in raw_words:
                    if not isinstance(w, dict) or not {"text", "start", "end"} <= set(w):
                        raise LyricsFormatError("each word must be {text, start, end}", source, k, shown)
                    words.append(
                        LyricWord(
                            str(w["text"]),
                            _as_time(w["start"], "word start", source, k, shown),
                            _as_time(w["end"], "word end", source, k, shown),
                        )
                    )
        elif isinstance(entry, (list, tuple)) and len(entry) in (2, 3):
            text, start = entry[0], entry[1]
            end = entry[2] if len(entry) == 3 else None
        else:
            raise LyricsFormatError(
                f"{what} must be a dict {{text, start, end}} or a tuple (text, start, end)", source, k, shown
            )
        if not isinstance(text, str):
            raise LyricsFormatError("field 'text' must be a string", source, k, shown)
        start_s = _as_time(start, "start", source, k, shown)
        end_s = math.nan if end is None else _as_time(end, "end", source, k, shown)
        items.append(_RawLine(LyricLine(text.strip(), start_s, end_s, words), k, shown, end is not None))
    return _finish_lines(items, source, duration, DEFAULT_LAST_LINE_SECONDS)


def parse_json_lyrics(text: str, source: str = "<string>", duration: float | None = None) -> list[LyricLine]:
    """Parse a JSON list of ``{"text", "start", "end"}`` (seconds; ``end`` optional, ``words``
    optional list of the same), or an object holding that list under ``"lines"`` / ``"lyrics"``.
    Line numbers in errors are 1-based entry positions."""
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LyricsFormatError(f"invalid JSON ({exc.msg})", source, exc.lineno) from None
    if isinstance(data, dict):
        for key in ("lines", "lyrics"):
            if isinstance(data.get(key), list):
                data = data[key]
                break
    if not isinstance(data, list):
        raise LyricsFormatError("expected a JSON list of {text, start, end} objects", source)
    return _entries_to_lines(data, source, duration)


# ----------------------------------------------------------------------------------------------
# Validation


def _validate_one(
    line: LyricLine, duration: float | None, source: str, lineno: int | None, shown: str
) -> None:
    def fail(msg: str) -> None:
        raise LyricsFormatError(msg, source, lineno, shown)

    if not (math.isfinite(line.start) and math.isfinite(line.end)):
        fail(f"times must be finite (start={line.start}, end={line.end})")
    if line.start < 0:
        fail(f"start {line.start:.3f} s is negative")
    if duration is not None and line.start >= duration:
        fail(f"start {line.start:.3f} s is at or beyond the audio's duration {duration:.3f} s")
    if not line.end > line.start:
        fail(f"end {line.end:.3f} s must be after start {line.start:.3f} s")
    for w in line.words or ():
        if not (math.isfinite(w.start) and math.isfinite(w.end)) or w.start < 0 or not w.end > w.start:
            fail(f"word {w.text!r} has invalid times start={w.start:.3f} s, end={w.end:.3f} s")


def validate_lines(
    lines: Sequence[LyricLine], duration: float | None = None, source: str = "<lines>"
) -> list[LyricLine]:
    """Check ``start >= 0``, ``end > start``, finite times and ``start < duration`` (if given).

    Returns the lines sorted by start. Raises :class:`LyricsFormatError` naming the 1-based line.
    """
    for k, line in enumerate(lines, start=1):
        if not isinstance(line, LyricLine):
            raise LyricsFormatError(f"expected a LyricLine, got {type(line).__name__}", source, k)
        _validate_one(line, duration, source, k, line.text)
    return sorted(lines, key=lambda ln: ln.start)


# ----------------------------------------------------------------------------------------------
# Auto-detection

_EXT_PARSERS = {".lrc": "lrc", ".srt": "srt", ".json": "json"}
_SRT_SNIFF_RE = re.compile(r"^\s*(?:\d+\s*\n)?\s*\d+:\d{1,2}:\d{1,2}[,.]\d+\s*-->", re.M)
_HAS_STAMP_RE = re.compile(r"^\s*\[\s*\d+\s*:\s*\d", re.M)


def _sniff(text: str) -> str:
    body = text.lstrip("\ufeff").lstrip()
    if body.startswith("{") or re.match(r"^\[\s*[{\]\[\"]", body):
        return "json"
    if _SRT_SNIFF_RE.match(body):
        return "srt"
    if _HAS_STAMP_RE.search(body) or re.match(r"^\[[A-Za-z#]+\s*:", body):
        return "lrc"
    return "plain"


def _looks_like_path(obj: str) -> bool:
    """A string names a file if it exists, or if it is one short line that is not LRC/SRT/JSON
    content and ends in a lyrics extension (so a missing file gives FileNotFoundError)."""
    if "\n" in obj or "\r" in obj or len(obj) > 4096:
        return False
    try:
        if os.path.isfile(obj):
            return True
    except (OSError, ValueError):
        return False
    return _sniff(obj) == "plain" and Path(obj).suffix.lower() in (".lrc", ".srt", ".json", ".txt")


def _parse_text(text: str, kind: str, source: str, duration: float | None) -> list[LyricLine]:
    if kind == "json":
        return parse_json_lyrics(text, source, duration)
    if kind == "srt":
        return parse_srt(text, source, duration)
    return parse_lrc(text, source, duration)


def read_lyrics(path_or_text: str | os.PathLike, duration: float | None = None) -> list[LyricLine]:
    """Read timed lyrics from a file (``.lrc``, ``.srt``, ``.json``; ``.txt`` and unknown
    extensions are sniffed) or from a string of LRC / SRT / JSON content.

    Raises FileNotFoundError for a missing file, :class:`LyricsFormatError` for bad content
    (including plain untimed text: use :func:`lyrics_from_any` for that).
    """
    if isinstance(path_or_text, os.PathLike) or (
        isinstance(path_or_text, str) and _looks_like_path(path_or_text)
    ):
        path = Path(path_or_text)
        if not path.is_file():
            raise FileNotFoundError(f"lyrics file not found: {path}")
        text = _read_text(path)
        kind = _EXT_PARSERS.get(path.suffix.lower()) or _sniff(text)
        if kind == "plain":
            raise LyricsFormatError("no [mm:ss.xx] timestamps found (untimed text)", str(path))
        return _parse_text(text, kind, str(path), duration)
    if not isinstance(path_or_text, str):
        raise TypeError(f"read_lyrics expects a path or a string, got {type(path_or_text).__name__}")
    kind = _sniff(path_or_text)
    if kind == "plain":
        raise LyricsFormatError("no [mm:ss.xx] timestamps found (untimed text)", "<string>")
    return _parse_text(path_or_text, kind, "<string>", duration)


def _read_text(path: Path) -> str:
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LyricsFormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", str(path)) from None


def _spread_plain(texts: list[str], duration: float | None, source: str) -> list[LyricLine]:
    texts = [t.strip() for t in texts if t.strip()]
    if not texts:
        return []
    if duration is None or not math.isfinite(duration) or duration <= 0:
        raise ValueError(
            f"{source}: lyrics have no timestamps; pass the audio's duration (seconds) to spread them evenly"
        )
    warnings.warn(
        f"{source}: lyrics have no timestamps; spreading {len(texts)} lines evenly over {duration:.2f} s",
        UserWarning,
        stacklevel=3,
    )
    step = float(duration) / len(texts)
    return [LyricLine(t, i * step, (i + 1) * step) for i, t in enumerate(texts)]


def lyrics_from_any(obj: Any, duration: float | None = None) -> list[LyricLine]:
    """Turn whatever a user has into validated lines sorted by start (seconds).

    Accepts: None (no lyrics -> ``[]``); LRC / SRT / JSON text; a path (``.lrc``, ``.srt``,
    ``.json``, ``.txt``); a list of :class:`LyricLine`, of ``(text, start[, end])`` tuples or of
    ``{text, start[, end]}`` dicts; or plain text lines without stamps (a string with newlines,
    a ``.txt`` file or a list of str), which are spread evenly over ``duration`` with a
    ``UserWarning`` (ValueError if ``duration`` is None).
    """
    if obj is None:
        return []
    if isinstance(obj, os.PathLike) or (isinstance(obj, str) and _looks_like_path(obj)):
        path = Path(obj)
        if not path.is_file():
            raise FileNotFoundError(f"lyrics file not found: {path}")
        text = _read_text(path)
        kind = _EXT_PARSERS.get(path.suffix.lower()) or _sniff(text)
        if kind == "plain":
            return _spread_plain(_split_lines(text), duration, str(path))
        return _parse_text(text, kind, str(path), duration)
    if isinstance(obj, str):
        kind = _sniff(obj)
        if kind == "plain":
            return _spread_plain(_split_lines(obj), duration, "<string>")
        return _parse_text(obj, kind, "<string>", duration)
    if isinstance(obj, Iterable):
        entries = list(obj)
        if not entries:
            return []
        if all(isinstance(e, str) for e in entries):
            return _spread_plain(entries, duration, "<lines>")
        return _entries_to_lines(entries, "<lines>", duration, what="item")
    raise TypeError(
        f"cannot read lyrics from {type(obj).__name__}: expected LRC/SRT/JSON text, a path, "
        "or a list of (text, start, end) / {text, start, end}"
    )


# ----------------------------------------------------------------------------------------------
# Writing


def _word_stamp(t_ms: int) -> str:
    return f"<{format_timestamp(t_ms / 1000)}>"


def format_lrc(lines: Sequence[LyricLine], last_line_seconds: float = DEFAULT_LAST_LINE_SECONDS) -> str:
    """Lines -> LRC text (``[mm:ss.xxx] text``, one line per row, sorted, ``\\n`` line ends).

    Round trip: ``parse_lrc(format_lrc(x)) == x`` within 1 ms for validated lines. Words are
    written as enhanced stamps; an end that the reader could not infer (a gap before the next
    line, a last line not :data:`DEFAULT_LAST_LINE_SECONDS` long, a word ending early) is written
    as a trailing ``<mm:ss.xxx>`` stamp. Newlines inside a text become spaces.
    """
    ordered = sorted(lines, key=lambda ln: ln.start)
    ms = [int(round(ln.start * 1000)) for ln in ordered]
    out: list[str] = []
    for i, line in enumerate(ordered):
        start_ms = ms[i]
        end_ms = int(round(line.end * 1000))
        nxt = next((s for s in ms[i + 1 :] if s > start_ms), None)
        inferred = nxt if nxt is not None else start_ms + int(round(last_line_seconds * 1000))
        text = re.sub(r"\s*[\r\n]+\s*", " ", line.text).strip()
        if line.words:
            # Mirrors _parse_enhanced: a word ends at the next stamp, a trailing stamp ends the line.
            parts: list[str] = []
            for j, w in enumerate(line.words):
                w_end = int(round(w.end * 1000))
                parts.append(_word_stamp(int(round(w.start * 1000))) + re.sub(r"\s+", " ", w.text).strip())
                if j + 1 < len(line.words):
                    if w_end != int(round(line.words[j + 1].start * 1000)):
                        parts.append(_word_stamp(w_end))
                elif w_end != end_ms:
                    parts += [_word_stamp(w_end), _word_stamp(end_ms)]
                elif end_ms != inferred:
                    parts.append(_word_stamp(end_ms))
            body = " ".join(parts)
        else:
            body = text
            if end_ms != inferred:
                body = f"{body} {_word_stamp(end_ms)}".strip()
        out.append(f"[{format_timestamp(start_ms / 1000)}] {body}".rstrip())
    return "\n".join(out) + ("\n" if out else "")


def write_lrc(path: str | os.PathLike, lines: Sequence[LyricLine]) -> Path:
    """Write lines as an LRC file (UTF-8, atomically). Returns the path."""
    from .io_utils import atomic_path

    path = Path(path)
    text = format_lrc(lines)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------------------------
# Frames, groups, shifts


def frame_line_index(
    lines: Sequence[LyricLine], num_frames: int, fps: float = 30.0, t0: float = 0.0, skip_empty: bool = True
) -> np.ndarray:
    """Index of the line sung at each frame: ``(num_frames,) int64``, ``-1`` where none.

    Frame ``f`` is the instant ``t0 + f / fps`` seconds; line ``i`` is active on
    ``[start, end)``. Where lines overlap the one that started last wins. With ``skip_empty``,
    lines with empty text (silence markers) count as no line. Indices refer to ``lines`` as given.
    """
    if num_frames < 0:
        raise ValueError(f"num_frames must be >= 0, got {num_frames}")
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    times = t0 + np.arange(int(num_frames), dtype=np.float64) / float(fps)
    index = np.full(int(num_frames), -1, dtype=np.int64)
    order = sorted(range(len(lines)), key=lambda i: lines[i].start)
    for i in order:
        line = lines[i]
        if skip_empty and not line.text.strip():
            continue
        # The tolerance keeps a frame that lands exactly on a stamp inside the line it opens.
        lo = np.searchsorted(times, line.start - 1e-9, side="left")
        hi = np.searchsorted(times, line.end - 1e-9, side="left")
        index[lo:hi] = i
    return index


def group_lines(lines: Sequence[LyricLine], window: float = 6.0) -> list[list[int]]:
    """The release's lyric groups, in the order the lines are given: a group opens at a line and
    takes the following lines while their start is less than ``window`` seconds after the
    opening line's start. Returns lists of indices into ``lines``."""
    groups: list[list[int]] = []
    for i, line in enumerate(lines):
        if groups and line.start - lines[groups[-1][0]].start < window - 1e-9:
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def sliced_groups(
    lines: Sequence[LyricLine] | str | os.PathLike, window: float = 6.0, drop_last: bool = True
) -> dict[str, str]:
    """Reproduce the release's ``sliced.json``: ``{"mm:ss.xxx" of a group's first line: text}``.

    ``lines`` are grouped in the order given (:func:`group_lines`). The release grouped the
    LRC's rows in **file order**, which differs from sorted order where a file is out of order
    (one song of the sample): pass the LRC path or text here (read with ``sort=False``) or
    ``parse_lrc(text, sort=False)`` to reproduce it exactly. Each line contributes
    ``" " + text`` (an empty-text line contributes nothing), the pieces are joined with a space
    and the result is left-stripped, so consecutive lines are separated by two spaces and an
    empty line leaves an extra space. The release drops its last group (``drop_last=True``).
    Verified byte for byte on all 13 songs of the sample.
    """
    if isinstance(lines, (str, os.PathLike)):
        if isinstance(lines, os.PathLike) or _looks_like_path(lines):
            path = Path(lines)
            if not path.is_file():
                raise FileNotFoundError(f"lyrics file not found: {path}")
            lines = parse_lrc(_read_text(path), source=str(path), sort=False)
        else:
            lines = parse_lrc(lines, sort=False)
    groups = group_lines(lines, window)
    if drop_last and groups:
        groups = groups[:-1]
    out: dict[str, str] = {}
    for g in groups:
        pieces = [(" " + lines[i].text) if lines[i].text else "" for i in g]
        out[format_timestamp(lines[g[0]].start)] = " ".join(pieces).lstrip()
    return out


def shift_lines(lines: Sequence[LyricLine], dt: float) -> list[LyricLine]:
    """Copies with every time (lines and words) moved by ``dt`` seconds. No clipping or checks."""
    return [
        LyricLine(
            ln.text,
            ln.start + dt,
            ln.end + dt,
            None if ln.words is None else [LyricWord(w.text, w.start + dt, w.end + dt) for w in ln.words],
        )
        for ln in lines
    ]


def window_lines(
    lines: Sequence[LyricLine], start: float, end: float, keep_empty: bool = False
) -> list[LyricLine]:
    """Lines overlapping ``[start, end)`` seconds, clipped to it and shifted so ``start`` is 0
    (times relative to the window, as a clip stores them). Words outside the window are dropped."""
    if not end > start:
        raise ValueError(f"window end {end} must be after start {start}")
    out: list[LyricLine] = []
    for ln in sorted(lines, key=lambda x: x.start):
        if ln.end <= start + 1e-9 or ln.start >= end - 1e-9 or (not keep_empty and not ln.text.strip()):
            continue
        words = None
        if ln.words is not None:
            words = [
                LyricWord(w.text, max(w.start, start) - start, min(w.end, end) - start)
                for w in ln.words
                if w.end > start + 1e-9 and w.start < end - 1e-9
            ]
        out.append(LyricLine(ln.text, max(ln.start, start) - start, min(ln.end, end) - start, words))
    return out
