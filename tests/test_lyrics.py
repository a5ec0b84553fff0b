"""Timed lyrics: LRC edge cases, SRT, JSON, errors, round trip, frame index, the sample."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset.core.lyrics import (
    DEFAULT_LAST_LINE_SECONDS,
    LyricLine,
    LyricsFormatError,
    LyricWord,
    format_lrc,
    format_timestamp,
    frame_line_index,
    group_lines,
    lyrics_from_any,
    parse_json_lyrics,
    parse_lrc,
    parse_srt,
    parse_timestamp,
    read_lyrics,
    shift_lines,
    sliced_groups,
    validate_lines,
    window_lines,
    write_lrc,
)


def _times(lines):
    return [(ln.text, round(ln.start, 6), round(ln.end, 6)) for ln in lines]


def _assert_same(a: list[LyricLine], b: list[LyricLine], tol: float = 1e-3) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.text == y.text
        assert x.start == pytest.approx(y.start, abs=tol)
        assert x.end == pytest.approx(y.end, abs=tol)
        assert (x.words is None) == (y.words is None)
        for wx, wy in zip(x.words or [], y.words or []):
            assert wx.text == wy.text
            assert wx.start == pytest.approx(wy.start, abs=tol)
            assert wx.end == pytest.approx(wy.end, abs=tol)


# ---------------------------------------------------------------------------------------------
# Timestamps


@pytest.mark.parametrize(
    "stamp,seconds",
    [
        ("00:12", 12.0),
        ("00:12.5", 12.5),
        ("00:12.50", 12.5),
        ("01:02.345", 62.345),
        ("01:02:34", 62.34),  # mm:ss:xx, centiseconds after a colon
        ("123:00.00", 7380.0),
        (" 00:01.00 ", 1.0),
    ],
)
def test_parse_timestamp_forms(stamp, seconds):
    assert parse_timestamp(stamp) == pytest.approx(seconds)


@pytest.mark.parametrize("bad", ["", "12.00", "00:60.00", "aa:bb", "00:1x.00", "-00:01.00"])
def test_parse_timestamp_rejects(bad):
    with pytest.raises(ValueError):
        parse_timestamp(bad)


def test_format_timestamp():
    assert format_timestamp(62.3454) == "01:02.345"
    assert format_timestamp(0.0) == "00:00.000"
    assert format_timestamp(59.9996) == "01:00.000"
    with pytest.raises(ValueError):
        format_timestamp(-1.0)


# ---------------------------------------------------------------------------------------------
# LRC


def test_basic_lrc_ends_from_next_start_and_default_last():
    lines = parse_lrc("[00:01.00] one\n[00:03.50] two\n[00:07.25] three\n")
    assert _times(lines) == [
        ("one", 1.0, 3.5),
        ("two", 3.5, 7.25),
        ("three", 7.25, 7.25 + DEFAULT_LAST_LINE_SECONDS),
    ]


def test_last_line_clipped_to_duration():
    lines = parse_lrc("[00:01.00] one\n[00:09.00] two\n", duration=10.0)
    assert lines[-1].end == pytest.approx(10.0)


def test_several_stamps_on_one_line_are_sorted():
    lines = parse_lrc("[00:12.00][00:40.00] chorus\n[00:20.00] verse\n")
    assert _times(lines) == [
        ("chorus", 12.0, 20.0),
        ("verse", 20.0, 40.0),
        ("chorus", 40.0, 40.0 + DEFAULT_LAST_LINE_SECONDS),
    ]


def test_stray_spaces_between_stamps_and_around_text():
    lines = parse_lrc("   [00:01.00]  [00:05.00]   hello  world   \n")
    assert [ln.text for ln in lines] == ["hello  world", "hello  world"]
    assert [ln.start for ln in lines] == [1.0, 5.0]


def test_offset_positive_shows_lyrics_earlier():
    lines = parse_lrc("[offset:+500]\n[00:02.00] a\n[00:04.00] b\n")
    assert [ln.start for ln in lines] == pytest.approx([1.5, 3.5])
    lines = parse_lrc("[offset:-250]\n[00:02.00] a\n")
    assert lines[0].start == pytest.approx(2.25)


def test_offset_making_times_negative_is_an_error():
    with pytest.raises(LyricsFormatError, match="negative"):
        parse_lrc("[offset:+3000]\n[00:02.00] a\n", source="song.lrc")


def test_metadata_tags_ignored():
    text = "[ar:Artist]\n[ti: A Title: with colon]\n[al:Album]\n[by:someone]\n[length: 03:20]\n[re:tool]\n[00:01.00] go\n"
    lines = parse_lrc(text)
    assert _times(lines) == [("go", 1.0, 1.0 + DEFAULT_LAST_LINE_SECONDS)]


def test_bom_crlf_blank_lines_unicode():
    text = "\ufeff[ti:x]\r\n\r\n[00:01.00] 日本語の歌詞 ✨\r\n   \r\n[00:02.5] Ça va — ¿qué? 🎵\r\n\r\n\r\n"
    lines = parse_lrc(text)
    assert [ln.text for ln in lines] == ["日本語の歌詞 ✨", "Ça va — ¿qué? 🎵"]
    assert [ln.start for ln in lines] == [1.0, 2.5]


def test_unicode_line_separator_inside_text_is_not_a_line_break():
    lines = parse_lrc("[00:01.00] a\u2028b\n[00:02.00] c\n")
    assert [ln.text for ln in lines] == ["a\u2028b", "c"]


@pytest.mark.parametrize(
    "stamp,seconds",
    [("00:01.5", 1.5), ("00:01.50", 1.5), ("00:01.500", 1.5), ("00:01:50", 1.5), ("00:01", 1.0)],
)
def test_stamp_precisions(stamp, seconds):
    assert parse_lrc(f"[{stamp}] x")[0].start == pytest.approx(seconds)


def test_empty_text_line_kept_as_silence_marker():
    lines = parse_lrc("[00:01.00] sing\n[00:03.00]\n[00:05.00] again\n")
    assert _times(lines) == [("sing", 1.0, 3.0), ("", 3.0, 5.0), ("again", 5.0, 9.0)]
    idx = frame_line_index(lines, num_frames=7, fps=1.0)
    assert idx.tolist() == [-1, 0, 0, -1, -1, 2, 2]


def test_enhanced_word_stamps():
    lines = parse_lrc("[00:10.00]<00:10.00>Hello <00:10.50>big <00:11.20>world<00:12.00>\n[00:15.00] next\n")
    first = lines[0]
    assert first.text == "Hello big world"
    assert first.end == pytest.approx(12.0)  # trailing stamp ends the line
    assert [(w.text, w.start, w.end) for w in first.words] == [
        ("Hello", 10.0, 10.5),
        ("big", 10.5, 11.2),
        ("world", 11.2, 12.0),
    ]
    assert lines[1].words is None


def test_enhanced_leading_text_and_line_end_from_next_line():
    lines = parse_lrc("[00:01.00]Oh <00:01.40>yeah\n[00:03.00] b\n")
    w = lines[0].words
    assert [(x.text, x.start, x.end) for x in w] == [("Oh", 1.0, 1.4), ("yeah", 1.4, 3.0)]


def test_enhanced_words_follow_each_repeat_and_offset():
    lines = parse_lrc("[offset:+1000]\n[00:10.00][00:20.00]<00:10.00>a <00:10.50>b\n")
    assert [ln.start for ln in lines] == pytest.approx([9.0, 19.0])
    assert [w.start for w in lines[1].words] == pytest.approx([19.0, 19.5])
    assert lines[1].words[-1].end == pytest.approx(19.0 + DEFAULT_LAST_LINE_SECONDS)


def test_angle_brackets_that_are_not_stamps_stay_text():
    lines = parse_lrc("[00:01.00] I <3 you <b>really</b>\n")
    assert lines[0].text == "I <3 you <b>really</b>"
    assert lines[0].words is None


def test_bracket_text_after_stamp_is_lyrics():
    assert parse_lrc("[00:01.00] [Chorus] la la")[0].text == "[Chorus] la la"


def test_equal_starts_share_the_next_later_start():
    lines = parse_lrc("[00:01.00] lead\n[00:01.00] backing\n[00:02.00] next\n")
    assert _times(lines)[:2] == [("lead", 1.0, 2.0), ("backing", 1.0, 2.0)]


@pytest.mark.parametrize(
    "text,line,needle",
    [
        ("[00:01.00] ok\nno stamp here\n", 2, "expected a line starting with a [mm:ss.xx] timestamp"),
        ("[00:01.00] ok\n\n[00:1x.00] bad\n", 3, "malformed timestamp"),
        ("[00:61.00] bad seconds\n", 1, "below 60"),
        ("[offset:soon]\n[00:01.00] a\n", 1, "offset"),
        ("[Chorus]\n", 1, "malformed tag"),
        ("[00:01.00] a\n[00:02.00]<00:0x.00>word\n", 2, "word timestamp"),
        ("[00:02.00]<00:03.00>b <00:02.50>a\n", 1, "backwards"),
        ("[00:01.00] ok\n[12.00] missing minutes\n", 2, "malformed"),
    ],
)
def test_malformed_lrc_names_source_and_line(text, line, needle):
    with pytest.raises(LyricsFormatError) as info:
        parse_lrc(text, source="songs/x/lyrics.lrc")
    err = info.value
    assert isinstance(err, ValueError)
    assert err.source == "songs/x/lyrics.lrc" and err.line == line
    msg = str(err)
    assert msg.startswith(f"songs/x/lyrics.lrc, line {line}: ")
    assert needle in msg
    bad_row = text.split("\n")[line - 1]
    assert repr(bad_row) in msg


def test_error_from_file_names_path(tmp_path):
    p = tmp_path / "bad.lrc"
    p.write_text("[00:01.00] fine\r\noops\r\n", encoding="utf-8")
    with pytest.raises(LyricsFormatError, match=r"bad\.lrc, line 2: .*'oops'"):
        read_lyrics(p)


def test_duration_validation_names_the_line():
    with pytest.raises(
        LyricsFormatError, match=r"line 2: start 12\.000 s is at or beyond the audio's duration 10\.000 s"
    ):
        parse_lrc("[00:01.00] a\n[00:12.00] too late\n", duration=10.0)


def test_non_utf8_file(tmp_path):
    p = tmp_path / "latin.lrc"
    p.write_bytes("[00:01.00] caf\xe9\n".encode("latin-1"))
    with pytest.raises(LyricsFormatError, match="UTF-8"):
        read_lyrics(p)


# ---------------------------------------------------------------------------------------------
# Round trip


def test_format_parse_round_trip_lines_words_gaps_unicode():
    lines = [
        LyricLine("first", 0.5, 2.0),
        LyricLine("gap after", 2.0, 3.1),  # ends before the next line: needs an explicit end
        LyricLine("", 4.0, 5.0),
        LyricLine(
            "we sing",
            5.0,
            9.0,
            [LyricWord("we", 5.0, 5.4), LyricWord("sing", 5.6, 8.0)],  # gap between words, early end
        ),
        LyricLine("été ☀ 夏", 9.0, 9.75),  # last line shorter than the default
        LyricLine("same start", 9.0, 9.75),
    ]
    text = format_lrc(lines)
    back = parse_lrc(text)
    _assert_same(back, lines)
    _assert_same(parse_lrc(format_lrc(back)), lines)


def test_round_trip_of_parsed_file_is_identity_on_text():
    src = "[00:01.000] a\n[00:02.000] <00:02.000>b <00:02.500>c\n[00:04.000] d\n"
    assert format_lrc(parse_lrc(src)) == src


def test_round_trip_millisecond_precision_random():
    rng = np.random.default_rng(3)
    starts = np.sort(rng.uniform(0, 200, size=40))
    lines = [LyricLine(f"line {i}", float(s), float(s + rng.uniform(0.2, 5.0))) for i, s in enumerate(starts)]
    back = parse_lrc(format_lrc(lines))
    _assert_same(back, lines, tol=1e-3)


def test_write_lrc_atomic_and_readable(tmp_path):
    lines = [LyricLine("a", 1.0, 2.0), LyricLine("b", 2.0, 6.0)]
    out = write_lrc(tmp_path / "sub" / "x.lrc", lines)
    _assert_same(read_lyrics(out), lines)
    assert [p.name for p in out.parent.iterdir()] == ["x.lrc"]


# ---------------------------------------------------------------------------------------------
# SRT and JSON

SRT = """1
00:00:01,000 --> 00:00:02,500
Hello <i>there</i>

2
00:00:03,000 --> 00:00:05,250 X1:10 X2:20
Two lines
of text

3
00:01:00.5 --> 00:01:02,000
日本
"""


def test_parse_srt():
    lines = parse_srt(SRT)
    assert _times(lines) == [
        ("Hello there", 1.0, 2.5),
        ("Two lines of text", 3.0, 5.25),
        ("日本", 60.5, 62.0),
    ]


def test_srt_errors_name_line():
    with pytest.raises(LyricsFormatError, match=r"line 2: expected an SRT cue time line"):
        parse_srt("1\n00:00:01 -> 00:00:02\nx\n")
    with pytest.raises(LyricsFormatError, match=r"line 2: end 1\.000 s must be after start 2\.000 s"):
        parse_srt("1\n00:00:02,000 --> 00:00:01,000\nx\n")


def test_parse_json_lyrics_and_optional_end():
    data = [
        {"text": "b", "start": 3.0, "end": 4.0},
        {"text": "a", "start": 1.0},
        {"text": "w", "start": 5.0, "end": 6.0, "words": [{"text": "w", "start": 5.0, "end": 5.5}]},
    ]
    lines = parse_json_lyrics(json.dumps(data))
    assert _times(lines) == [("a", 1.0, 3.0), ("b", 3.0, 4.0), ("w", 5.0, 6.0)]
    assert lines[2].words[0].end == 5.5
    wrapped = parse_json_lyrics(json.dumps({"lines": data}))
    _assert_same(wrapped, lines)


@pytest.mark.parametrize(
    "data,needle",
    [
        ([{"text": "a"}], "missing the field"),
        ([{"text": "a", "start": "soon"}], "start is not a time"),
        ([{"text": 3, "start": 1.0}], "'text' must be a string"),
        ([{"text": "a", "start": -1.0, "end": 1.0}], "negative"),
        ({"x": 1}, "expected a JSON list"),
    ],
)
def test_json_errors(data, needle):
    with pytest.raises(LyricsFormatError, match=needle):
        parse_json_lyrics(json.dumps(data), source="l.json")


def test_invalid_json_reports_line():
    with pytest.raises(LyricsFormatError, match=r"l\.json, line 2: invalid JSON"):
        parse_json_lyrics('[\n{"text": }]', source="l.json")


# ---------------------------------------------------------------------------------------------
# read_lyrics / lyrics_from_any


def test_read_lyrics_by_extension_and_sniffing(tmp_path):
    lrc = tmp_path / "a.lrc"
    lrc.write_text("[00:01.00] x\n", encoding="utf-8")
    srt = tmp_path / "a.srt"
    srt.write_text(SRT, encoding="utf-8")
    js = tmp_path / "a.json"
    js.write_text(json.dumps([{"text": "j", "start": 1, "end": 2}]), encoding="utf-8")
    txt = tmp_path / "a.txt"
    txt.write_text(SRT, encoding="utf-8")
    assert read_lyrics(lrc)[0].text == "x"
    assert len(read_lyrics(str(srt))) == 3
    assert read_lyrics(js)[0].text == "j"
    assert len(read_lyrics(txt)) == 3  # .txt is sniffed
    assert read_lyrics("[00:01.00] inline")[0].text == "inline"
    assert read_lyrics(SRT)[0].text == "Hello there"
    with pytest.raises(FileNotFoundError, match="missing.lrc"):
        read_lyrics(tmp_path / "missing.lrc")


def test_lyrics_from_any_forms(tmp_path):
    expected = [("a", 0.0, 1.0), ("b", 1.0, 3.0)]
    assert _times(lyrics_from_any([("b", 1.0, 3.0), ("a", 0.0, 1.0)])) == expected
    assert (
        _times(lyrics_from_any([{"text": "a", "start": 0, "end": 1}, {"text": "b", "start": 1, "end": 3}]))
        == expected
    )
    assert _times(lyrics_from_any([LyricLine("a", 0.0, 1.0), LyricLine("b", 1.0, 3.0)])) == expected
    assert _times(lyrics_from_any("[00:00.00] a\n[00:01.00] b\n", duration=3.0)) == expected
    p = tmp_path / "l.lrc"
    p.write_text("[00:00.00] a\n[00:01.00] b\n", encoding="utf-8")
    assert _times(lyrics_from_any(p, duration=3.0)) == expected
    assert lyrics_from_any(None) == []
    assert lyrics_from_any([]) == []


def test_plain_lines_spread_over_duration_with_warning(tmp_path):
    with pytest.warns(UserWarning, match="no timestamps"):
        lines = lyrics_from_any("first line\n\nsecond line\nthird\n", duration=6.0)
    assert _times(lines) == [("first line", 0.0, 2.0), ("second line", 2.0, 4.0), ("third", 4.0, 6.0)]
    p = tmp_path / "plain.txt"
    p.write_text("one\ntwo\n", encoding="utf-8")
    with pytest.warns(UserWarning):
        assert _times(lyrics_from_any(p, duration=4.0)) == [("one", 0.0, 2.0), ("two", 2.0, 4.0)]
    with pytest.warns(UserWarning):
        assert len(lyrics_from_any(["x", "y"], duration=2.0)) == 2
    with pytest.raises(ValueError, match="duration"):
        lyrics_from_any("no stamps at all")


def test_lyrics_from_any_validation_names_item():
    with pytest.raises(
        LyricsFormatError, match=r"<lines>, line 2: end 1\.000 s must be after start 2\.000 s"
    ):
        lyrics_from_any([("a", 0.0, 1.0), ("b", 2.0, 1.0)])
    with pytest.raises(LyricsFormatError, match=r"line 1: start 5\.000 s is at or beyond"):
        lyrics_from_any([("late", 5.0, 6.0)], duration=4.0)
    with pytest.raises(LyricsFormatError, match="must be a dict"):
        lyrics_from_any([("a",)])
    with pytest.raises(TypeError):
        lyrics_from_any(3.5)


def test_validate_lines_sorts_and_checks():
    out = validate_lines([LyricLine("b", 2.0, 3.0), LyricLine("a", 0.0, 1.0)])
    assert [ln.text for ln in out] == ["a", "b"]
    with pytest.raises(LyricsFormatError, match="finite"):
        validate_lines([LyricLine("a", float("nan"), 1.0)])


# ---------------------------------------------------------------------------------------------
# Frames, groups, shifts


def test_frame_line_index_boundaries_and_t0():
    lines = [LyricLine("a", 0.1, 0.2), LyricLine("b", 0.2, 0.5)]
    idx = frame_line_index(lines, num_frames=18, fps=30)
    assert idx.dtype == np.int64 and idx.shape == (18,)
    # frame 3 is exactly 0.1 s (opens "a"), frame 6 exactly 0.2 s (opens "b"), 15 = 0.5 s ends it.
    assert idx[:3].tolist() == [-1] * 3
    assert idx[3:6].tolist() == [0] * 3
    assert idx[6:15].tolist() == [1] * 9
    assert idx[15:].tolist() == [-1] * 3
    shifted = frame_line_index(lines, num_frames=3, fps=30, t0=0.2)
    assert shifted.tolist() == [1, 1, 1]
    assert frame_line_index(lines, 0).shape == (0,)


def test_frame_line_index_overlap_latest_wins():
    lines = [LyricLine("long", 0.0, 2.0), LyricLine("short", 0.5, 1.0)]
    assert frame_line_index(lines, 4, fps=2).tolist() == [0, 1, 0, 0]


def test_sliced_groups_rule():
    lines = parse_lrc(
        "[00:01.000] a\n[00:03.000] b\n[00:06.999] c\n[00:07.000]\n[00:09.000] d\n[00:20.000] e\n"
    )
    # groups: [a b c] (within 6 s of 1.0), [<empty> d] (7.0, 9.0), [e] (dropped by the release)
    assert group_lines(lines) == [[0, 1, 2], [3, 4], [5]]
    assert sliced_groups(lines) == {"00:01.000": "a  b  c", "00:07.000": "d"}
    assert sliced_groups(lines, drop_last=False)["00:20.000"] == "e"


def test_shift_and_window_lines():
    lines = [
        LyricLine("a", 1.0, 3.0, [LyricWord("a", 1.0, 3.0)]),
        LyricLine("b", 3.0, 8.0),
        LyricLine("", 8.0, 9.0),
    ]
    moved = shift_lines(lines, -1.0)
    assert _times(moved) == [("a", 0.0, 2.0), ("b", 2.0, 7.0), ("", 7.0, 8.0)]
    assert moved[0].words[0].start == 0.0 and lines[0].start == 1.0  # copies
    win = window_lines(lines, 2.0, 5.0)
    assert _times(win) == [("a", 0.0, 1.0), ("b", 1.0, 3.0)]
    assert (win[0].words[0].start, win[0].words[0].end) == (0.0, 1.0)


def test_to_dict():
    line = LyricLine("a", 1.0, 2.0, [LyricWord("a", 1.0, 2.0)])
    assert line.to_dict() == {
        "text": "a",
        "start": 1.0,
        "end": 2.0,
        "words": [{"text": "a", "start": 1.0, "end": 2.0}],
    }
    assert LyricLine("b", 0.0, 1.0).to_dict()["words"] is None


# ---------------------------------------------------------------------------------------------
# The real release sample


def _sample_songs(sample_dir: Path) -> list[Path]:
    songs = sorted(p.parent for p in sample_dir.glob("Songs_*/*/lyrics.lrc"))
    if not songs:
        pytest.skip("no lyrics.lrc in the sample")
    return songs


def test_every_sample_lrc_parses(sample_dir):
    for song in _sample_songs(sample_dir):
        path = song / "lyrics.lrc"
        lines = read_lyrics(path)
        rows = [r for r in path.read_text(encoding="utf-8").splitlines() if r.strip()]
        assert len(lines) == len(rows), song.name
        assert all(a.start <= b.start for a, b in zip(lines, lines[1:]))
        assert all(ln.end > ln.start for ln in lines)
        _assert_same(parse_lrc(format_lrc(lines)), lines)


def test_sliced_groups_reproduce_sample(sample_dir):
    for song in _sample_songs(sample_dir):
        expected = json.loads((song / "sliced.json").read_text(encoding="utf-8"))
        got = sliced_groups(song / "lyrics.lrc")
        # Same keys, same order, same text byte for byte (the release drops its last group).
        assert list(got.items()) == list(expected.items()), song.name
        in_file_order = parse_lrc((song / "lyrics.lrc").read_text(encoding="utf-8"), sort=False)
        assert sliced_groups(in_file_order) == got


def test_one_line_lrc_mentioning_a_file_name_is_content_not_a_path():
    assert read_lyrics("[00:01.00] see notes.txt")[0].text == "see notes.txt"
    assert lyrics_from_any("[00:01.00] lyrics.lrc")[0].text == "lyrics.lrc"
    with pytest.raises(FileNotFoundError):
        lyrics_from_any("does/not/exist.lrc")


def test_json_list_of_lists_is_sniffed():
    lines = read_lyrics('[["a", 1, 2], ["b", 2]]')
    assert _times(lines) == [("a", 1.0, 2.0), ("b", 2.0, 2.0 + DEFAULT_LAST_LINE_SECONDS)]
