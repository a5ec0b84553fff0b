"""``justlmd ingest``: a video made here with FFmpeg + EasyMocap-format JSON written here from a
known motion -> a song folder in the release's layout that the builder loads back."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from justlmd.lmd_dataset.core.easymocap import canonicalize, load_smplfull, motion_to_smplfull
from justlmd.lmd_dataset.core.motion import Motion
from justlmd.lmd_dataset.core.rotations import axis_angle_to_quaternion
from justlmd.lmd_dataset.ingest.song import IngestError, find_mocap, ingest_song, report_path_for

pytestmark = pytest.mark.skipif(
    shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None, reason="needs the ffmpeg/ffprobe CLI"
)

SECONDS = 8
FPS = 30
FIRST_LYRIC = 1.0
S0 = 30  # mocap frames before the first lyric: round(1.0 s * 30 fps)
LRC = """[ti:Test Song]
[00:01.000] Hello up there
[00:02.500] Clap your hands
[00:04.000]   Spin around now
[00:07.000] Wave goodbye
"""


def _ffmpeg(*args: str) -> None:
    subprocess.run(["ffmpeg", "-nostdin", "-v", "error", "-y", *args], check=True)


def _video(path: Path, fps: int = FPS, audio: bool = True) -> Path:
    """A SECONDS-long H.264 test pattern, with a 440 Hz tone as AAC unless ``audio`` is False."""
    args = ["-f", "lavfi", "-i", f"testsrc=size=160x120:rate={fps}"]
    if audio:
        args += ["-f", "lavfi", "-i", "sine=frequency=440:sample_rate=44100"]
    args += ["-t", str(SECONDS), "-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p"]
    args += ["-c:a", "aac"] if audio else ["-an"]
    _ffmpeg(*args, str(path))
    return path


def _motion(num_frames: int, fps: int = FPS, seed: int = 0) -> Motion:
    """Smooth joint rotations, a slow turn and a sway, canonicalised (y-up, ground at 0)."""
    t = np.arange(num_frames) / fps
    rng = np.random.default_rng(seed)
    amp, freq = rng.uniform(0.05, 0.3, 72), rng.uniform(0.3, 1.5, 72)
    poses = amp * np.sin(2 * np.pi * freq * t[:, None] + rng.uniform(0, 2 * np.pi, 72))
    poses[:, :3] = 0.0
    poses[:, 1] = 0.6 * np.sin(0.5 * t)
    trans = np.stack([0.3 * np.sin(0.4 * t), 0.9 + 0.03 * np.sin(4 * np.pi * t), 0.2 * np.cos(0.3 * t)], 1)
    poses, trans, _ = canonicalize(poses, trans, fps)
    return Motion(poses, trans, fps=fps, betas=rng.normal(size=10) * 0.5)


def _write_frames(folder: Path, frames: dict, frame_numbers, style: str = "list", extra=None) -> Path:
    """EasyMocap per-frame files: ``list`` = ``write_smpl`` (a list of people), ``annots`` = the
    newer writer (``{K, R, T, annots}``, what ``smplfull/`` holds). ``extra``: k -> more people."""
    folder.mkdir(parents=True, exist_ok=True)
    for k in frame_numbers:
        entry = frames[f"{k:06d}"]
        people = list(entry["annots"]) + list((extra or {}).get(k, []))
        data = people if style == "list" else {**entry, "annots": people}
        (folder / f"{k:06d}.json").write_text(json.dumps(data), encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def media(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("media")
    (d / "song.lrc").write_text(LRC, encoding="utf-8")
    return {
        "clip": _video(d / "clip.mp4"),
        "silent": _video(d / "silent.mp4", audio=False),
        "lrc": d / "song.lrc",
    }


@pytest.fixture(scope="module")
def source() -> tuple[Motion, dict]:
    """The known motion (SECONDS at 30 fps) and its camera-space smplfull dict. A level camera
    (tilt 0) so that camera -> world is exact; see test_ingest_loads_through_builder."""
    motion = _motion(SECONDS * FPS)
    return motion, _int_ids(motion_to_smplfull(motion, camera_distance=2.6, tilt_deg=0.0))


def _int_ids(frames: dict) -> dict:
    # EasyMocap writes person ids as integers.
    for entry in frames.values():
        for person in entry["annots"]:
            person["id"] = int(person["id"])
    return frames


def _expected_frames(audio_seconds: float, mocap_frames_left: int) -> int:
    # Output frame f lies at FIRST_LYRIC + f / 30 s; the last one's 1/30 s must end inside the audio.
    return min(mocap_frames_left, int(np.floor((audio_seconds - FIRST_LYRIC) * FPS + 1e-6)))


def _assert_nothing_written(root: Path) -> None:
    assert not root.exists(), f"a refused ingest left {sorted(root.rglob('*'))}"


def test_ingest_layout_and_trimming(tmp_path, media, source):
    motion, frames = source
    data = tmp_path / "easymocap_data"  # laid out as mocap.py --work internet writes it
    _write_frames(data / "output-smpl-3d" / "smplfull" / "video", frames, range(len(frames)), style="annots")
    assert find_mocap(data) == ("per-frame", data / "output-smpl-3d" / "smplfull" / "video")
    out = tmp_path / "raw" / "Songs_New" / "TestSong"
    report = ingest_song(out, media["lrc"], data, video=media["clip"])

    assert sorted(p.name for p in out.iterdir()) == [
        "audio.wav",
        "lyrics.lrc",
        "sliced.json",
        "smplfull.json",
    ]
    # Frame 0 = the first lyric: round(1.0 s * 30) = 30 frames trimmed; the rest (210) fits in the
    # soundtrack (ffmpeg's AAC makes it 8.011 s; the motion may not run past the audio's end).
    s0 = S0
    assert report.frames_trimmed == s0 and report.first_lyric_time == FIRST_LYRIC
    assert report.frames == _expected_frames(report.audio["duration"], SECONDS * FPS - s0)
    assert report.frames >= SECONDS * FPS - s0 - 1 and report.seconds == pytest.approx(report.frames / 30)
    assert report.warnings == []
    assert report.person_id == 0 and report.gaps_filled == [] and report.lyric_lines == 4
    # The report sits beside the folder, not inside it.
    rpath = report_path_for(out)
    assert rpath == out.parent / "TestSong.ingest.json"
    assert json.loads(rpath.read_text())["frames"] == report.frames

    # smplfull.json: the release's schema, camera space exactly as given, keys 000000.. without gaps.
    written = json.loads((out / "smplfull.json").read_text())
    assert list(written) == [f"{f:06d}" for f in range(report.frames)]
    for f in (0, 1, report.frames // 2, report.frames - 1):
        entry = written[f"{f:06d}"]
        assert set(entry) == {"K", "R", "T", "annots"} and len(entry["annots"]) == 1
        assert entry["R"] == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        assert entry["T"] == [[0.0], [0.0], [0.0]]
        src = frames[f"{f + s0:06d}"]["annots"][0]
        got = entry["annots"][0]
        assert set(got) == {"id", "shapes", "poses", "Rh", "Th"}
        for key in ("shapes", "poses", "Rh", "Th"):
            assert got[key] == src[key], key
    fit = load_smplfull(out / "smplfull.json")
    assert fit.num_frames == report.frames and fit.poses.shape == (report.frames, 72)

    # audio.wav: the untrimmed soundtrack, 18 kHz stereo 16-bit.
    import soundfile

    info = soundfile.info(str(out / "audio.wav"))
    assert (info.samplerate, info.channels, info.subtype) == (18000, 2, "PCM_16")
    assert info.frames / info.samplerate == pytest.approx(SECONDS, abs=0.1)
    # lyrics.lrc normalised (metadata dropped, stripped text, mm:ss.xxx); times on the audio clock.
    lrc = (out / "lyrics.lrc").read_text().splitlines()
    assert lrc == [
        "[00:01.000] Hello up there",
        "[00:02.500] Clap your hands",
        "[00:04.000] Spin around now",
        "[00:07.000] Wave goodbye",
    ]
    # sliced.json: the release's 6 s rule (a group takes the lines starting < 6 s after its first
    # line; 7.0 - 1.0 = 6 opens a new one), texts joined by two spaces, in order, all groups kept.
    text = (out / "sliced.json").read_text()
    assert list(json.loads(text).items()) == [
        ("00:01.000", "Hello up there  Clap your hands  Spin around now"),
        ("00:07.000", "Wave goodbye"),
    ]
    assert text.startswith('{\n    "00:01.000"')  # indent=4 like the release


def test_ingest_loads_through_builder(tmp_path, media, source):
    builder = pytest.importorskip("justlmd.lmd_dataset.hub.builder")
    motion, frames = source
    mocap = _write_frames(tmp_path / "smpl", frames, range(len(frames)), style="list")
    root = tmp_path / "raw"
    report = ingest_song(root / "Songs_New" / "TestSong", media["lrc"], mocap, video=media["clip"])
    ds = builder.build_dataset(root, "songs", cache_dir=tmp_path / "cache", validation_fraction=0.0)
    rows = [row for split in ds.values() for row in split]
    assert len(rows) == 1 and rows[0]["id"] == "TestSong" and rows[0]["group"] == "New"
    row = rows[0]
    assert row["num_frames"] == report.frames and row["motion_offset"] == pytest.approx(FIRST_LYRIC)
    assert [ln["text"] for ln in row["lyrics"]] == [
        "Hello up there",
        "Clap your hands",
        "Spin around now",
        "Wave goodbye",
    ]
    # The builder canonicalises the song it reads: levels the ground fitted on *these* frames and
    # centres their mean x/z. The trimmed source is no longer centred (and its per-second ground
    # points differ), so the reference is the same canonicalisation of the trimmed source motion.
    trimmed = motion.slice(S0, S0 + report.frames)  # frame 0 = mocap frame round(1.0 s * 30)
    ref_poses, ref_trans, _ = canonicalize(trimmed.poses, trimmed.trans)
    got = Motion(np.asarray(row["poses"]), np.asarray(row["trans"]))
    ref = Motion(ref_poses, ref_trans)
    assert np.abs(got.joints() - ref.joints()).max() < 1e-5
    assert np.abs(np.asarray(row["trans"]) - ref_trans).max() < 1e-5
    # And up to that re-centring, it is the source motion itself (within a few mm of re-levelling).
    assert np.abs(got.joints() - trimmed.joints()).max() < 0.1


def test_merged_smplfull_and_audio_file_via_cli(tmp_path, media, source, capsys):
    from justlmd.cli import main

    motion, frames = source
    merged = tmp_path / "smplfull.json"
    merged.write_text(json.dumps(frames), encoding="utf-8")
    wav = tmp_path / "music.wav"
    _ffmpeg("-i", str(media["clip"]), "-vn", "-c:a", "pcm_s16le", str(wav))
    out = tmp_path / "raw" / "Songs_New" / "FromWav"
    rc = main(
        [
            "ingest",
            "--audio",
            str(wav),
            "--mocap",
            str(merged),
            "--lyrics",
            str(media["lrc"]),
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert rc == 0 and "ingested FromWav" in printed and "no video given" in printed
    written = json.loads((out / "smplfull.json").read_text())
    assert written["000000"]["annots"][0]["Th"] == frames[f"{S0:06d}"]["annots"][0]["Th"]
    # K comes from the merged file (EasyMocap stores the camera with every frame).
    assert written["000000"]["K"] == frames["000000"]["K"]
    # A second run refuses to overwrite, through the CLI's one-line error.
    rc = main(
        [
            "ingest",
            "--audio",
            str(wav),
            "--mocap",
            str(merged),
            "--lyrics",
            str(media["lrc"]),
            "--out",
            str(out),
        ]
    )
    assert rc == 2 and "exists and is not empty" in capsys.readouterr().err


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    qa = axis_angle_to_quaternion(torch.as_tensor(a.reshape(-1, 3)))
    qb = axis_angle_to_quaternion(torch.as_tensor(b.reshape(-1, 3)))
    return (2 * torch.acos((qa * qb).sum(-1).abs().clamp(max=1))).numpy()


def test_gaps_refused_or_interpolated(tmp_path, media, source):
    motion, frames = source
    n = len(frames)
    # Frames 100-101 are written without the person, 102-104 are missing: one 5-frame gap.
    mocap = _write_frames(tmp_path / "smpl", frames, [k for k in range(n) if not 100 <= k <= 104])
    for k in (100, 101):
        (mocap / f"{k:06d}.json").write_text("[]", encoding="utf-8")
    out = tmp_path / "raw" / "Songs_New" / "Gappy"
    with pytest.raises(
        IngestError, match=r"person 0 is missing in mocap frames 100\.\.104 \(5 frames.*--interpolate-gaps"
    ):
        ingest_song(out, media["lrc"], mocap, video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")
    with pytest.raises(IngestError, match="longer than the limit of 4 frames"):
        ingest_song(out, media["lrc"], mocap, video=media["clip"], interpolate_gaps=True, max_gap_frames=4)
    _assert_nothing_written(tmp_path / "raw")

    report = ingest_song(
        out, media["lrc"], mocap, video=media["clip"], interpolate_gaps=True, max_gap_frames=5
    )
    assert report.gaps_filled == [
        {"mocap_frame": 100, "frames": 5, "method": "slerp", "output_frame": 100 - S0}
    ]
    assert report.frames_filled == 5 and any("interpolated" in w for w in report.warnings)
    written = json.loads((out / "smplfull.json").read_text())
    s0 = report.frames_trimmed

    def field(k: int, key: str, src: bool) -> np.ndarray:
        entry = frames[f"{k:06d}"] if src else written[f"{k - s0:06d}"]
        return np.asarray(entry["annots"][0][key][0])

    left, right = 99, 105
    for k in range(100, 105):
        t = (k - left) / (right - left)
        th = (1 - t) * field(left, "Th", True) + t * field(right, "Th", True)
        np.testing.assert_allclose(field(k, "Th", False), th, atol=1e-12)
        for key in ("Rh", "poses"):
            # slerp: the rotation is the fraction t of the way along the arc, for every joint.
            d_left = _angle(field(left, key, True), field(k, key, False))
            d_total = _angle(field(left, key, True), field(right, key, True))
            np.testing.assert_allclose(d_left, t * d_total, atol=1e-9)
    # Frames around the gap are untouched.
    assert field(99, "Th", False).tolist() == field(99, "Th", True).tolist()


def test_two_people_need_a_choice(tmp_path, media, source):
    motion, frames = source
    other = {}
    for k in range(len(frames)):
        p = json.loads(json.dumps(frames[f"{k:06d}"]["annots"][0]))
        p["id"], p["Th"] = 1, [[p["Th"][0][0] + 1.0, p["Th"][0][1], p["Th"][0][2]]]
        other[k] = [p]
    mocap = _write_frames(tmp_path / "smpl", frames, range(len(frames)), extra=other)
    out = tmp_path / "raw" / "Songs_New" / "Duet"
    with pytest.raises(IngestError, match=r"several people.*id 0: 240 frames, id 1: 240 frames.*--person"):
        ingest_song(out, media["lrc"], mocap, video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")
    report = ingest_song(out, media["lrc"], mocap, video=media["clip"], person_id="1")
    assert report.person_id == 1 and report.people == {"0": 240, "1": 240}
    written = json.loads((out / "smplfull.json").read_text())
    assert written["000000"]["annots"][0]["Th"] == other[S0][0]["Th"]
    # write_smpl's files carry no camera: K is EasyMocap's blank camera for the 160x120 video.
    assert written["000000"]["K"] == [[144.0, 0.0, 80.0], [0.0, 144.0, 60.0], [0.0, 0.0, 1.0]]
    with pytest.raises(IngestError, match="person id '7' is not in the mocap"):
        ingest_song(
            tmp_path / "raw2" / "Songs_X" / "S", media["lrc"], mocap, video=media["clip"], person_id=7
        )


def test_refusals_leave_nothing(tmp_path, media, source):
    motion, frames = source
    mocap = _write_frames(tmp_path / "smpl", frames, range(len(frames)))
    out = tmp_path / "raw" / "Songs_New" / "Bad"

    with pytest.raises(IngestError, match=r"silent\.mp4: the video has no audio stream"):
        ingest_song(out, media["lrc"], mocap, video=media["silent"])
    _assert_nothing_written(tmp_path / "raw")

    late = tmp_path / "late.lrc"
    late.write_text(LRC + "[00:09.000] After the music\n", encoding="utf-8")
    with pytest.raises(
        IngestError, match=r"lyrics outside the audio.*late\.lrc, line 6: start 9\.000 s is at or beyond"
    ):
        ingest_song(out, late, mocap, video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")

    short = _write_frames(tmp_path / "short", frames, range(120))  # 4 s of mocap for an 8 s video
    with pytest.raises(
        IngestError, match=r"the mocap has 120 frames \(4\.00 s.*video .*clip\.mp4 has 240 frames"
    ):
        ingest_song(out, media["lrc"], short, video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")

    with pytest.raises(IngestError, match=r"the video runs at 30\.000 fps but --fps is 25"):
        ingest_song(out, media["lrc"], mocap, video=media["clip"], fps=25)
    _assert_nothing_written(tmp_path / "raw")

    with pytest.raises(IngestError, match="max_gap_frames only applies with interpolate_gaps"):
        ingest_song(out, media["lrc"], mocap, video=media["clip"], max_gap_frames=3)

    merged = dict(frames)
    merged["000075"] = json.loads(json.dumps(frames["000075"]))
    merged["000075"]["annots"][0]["Th"] = [[0.0, float("nan"), 2.0]]
    (tmp_path / "smplfull.json").write_text(json.dumps(merged))
    with pytest.raises(IngestError, match=r"smplfull\.json: frame 000075, person 0 field 'Th': contains NaN"):
        ingest_song(out, media["lrc"], tmp_path / "smplfull.json", video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")

    broken = _write_frames(tmp_path / "broken", frames, range(len(frames)))
    entry = json.loads((broken / "000070.json").read_text())
    entry[0]["poses"] = [entry[0]["poses"][0][:69]]
    (broken / "000070.json").write_text(json.dumps(entry))
    with pytest.raises(
        IngestError, match=r"000070\.json, person 0 field 'poses': expected 72 numbers, got 69"
    ):
        ingest_song(out, media["lrc"], broken, video=media["clip"])
    _assert_nothing_written(tmp_path / "raw")


def test_other_frame_rate_is_resampled(tmp_path, media):
    """A 60 fps video and mocap: output frame f is mocap frame 2 * f after the trim."""
    clip60 = _video(tmp_path / "clip60.mp4", fps=60)
    motion = _motion(SECONDS * 60, fps=60, seed=1)
    frames = _int_ids(motion_to_smplfull(motion))
    mocap = _write_frames(tmp_path / "smpl", frames, range(len(frames)))
    out = tmp_path / "raw" / "Songs_New" / "Sixty"
    with pytest.raises(IngestError, match="runs at 60.000 fps but --fps is 30"):
        ingest_song(out, media["lrc"], mocap, video=clip60)
    report = ingest_song(out, media["lrc"], mocap, video=clip60, fps=60)
    assert report.fps == 30 and report.mocap_fps == 60 and report.frames_trimmed == 2 * S0
    assert report.frames == _expected_frames(report.audio["duration"], SECONDS * FPS - S0)
    assert any("resampled" in w for w in report.warnings)
    written = json.loads((out / "smplfull.json").read_text())
    for f in (0, 1, 77, report.frames - 1):
        src = frames[f"{2 * S0 + 2 * f:06d}"]["annots"][0]
        got = written[f"{f:06d}"]["annots"][0]
        for key in ("poses", "Rh", "Th"):
            np.testing.assert_allclose(got[key][0], src[key][0], atol=1e-9)


def test_motion_ending_before_the_last_lyric_warns(tmp_path, media, source):
    motion, frames = source
    n = len(frames)
    mocap = _write_frames(tmp_path / "smpl", frames, range(200))
    for k in range(200, n):  # the dancer leaves the picture at 6.67 s; the video goes on
        (mocap / f"{k:06d}.json").write_text("[]", encoding="utf-8")
    report = ingest_song(tmp_path / "raw" / "Songs_New" / "Early", media["lrc"], mocap, video=media["clip"])
    assert report.frames == 200 - S0 and report.frames_dropped_end == n - 200
    assert any("before the last lyric line (7.000 s)" in w for w in report.warnings)


def test_find_mocap_layouts(tmp_path, source):
    _, frames = source
    # Older EasyMocap: <out>/smpl/000000.json beside <out>/keypoints3d/000000.json.
    old = tmp_path / "old"
    _write_frames(old / "smpl", frames, range(3))
    _write_frames(old / "keypoints3d", frames, range(3))
    assert find_mocap(old) == ("per-frame", old / "smpl")
    # mocap.py --work internet: <data>/output-smpl-3d/{smpl,smplfull}/video/; smplfull/ preferred.
    data = tmp_path / "data"
    _write_frames(data / "output-smpl-3d" / "smpl" / "video", frames, range(3))
    _write_frames(data / "output-smpl-3d" / "smplfull" / "video", frames, range(3), style="annots")
    assert find_mocap(data) == ("per-frame", data / "output-smpl-3d" / "smplfull" / "video")
    assert find_mocap(data / "output-smpl-3d") == (
        "per-frame",
        data / "output-smpl-3d" / "smplfull" / "video",
    )
    assert find_mocap(data / "output-smpl-3d" / "smpl") == (
        "per-frame",
        data / "output-smpl-3d" / "smpl" / "video",
    )
    # The release's own layout: output-smpl-3d/smplfull.json.
    rel = tmp_path / "release"
    (rel / "output-smpl-3d").mkdir(parents=True)
    (rel / "output-smpl-3d" / "smplfull.json").write_text("{}")
    assert find_mocap(rel) == ("merged", rel / "output-smpl-3d" / "smplfull.json")
    # Two cameras: which one was the dance video is not ours to guess.
    _write_frames(data / "output-smpl-3d" / "smplfull" / "video2", frames, range(3))
    with pytest.raises(IngestError, match=r"several camera folders with frame files \(video, video2\)"):
        find_mocap(data)
    (tmp_path / "empty").mkdir()
    with pytest.raises(IngestError, match="no EasyMocap output found"):
        find_mocap(tmp_path / "empty")


def test_gap_at_the_first_lyric(tmp_path, media, source):
    motion, frames = source
    n = len(frames)
    # Missing 25-34 straddles frame S0 = 30: filled by slerp between frames 24 and 35.
    mocap = _write_frames(tmp_path / "a", frames, [k for k in range(n) if not 25 <= k <= 34])
    out = tmp_path / "raw" / "Songs_New" / "Straddle"
    report = ingest_song(out, media["lrc"], mocap, video=media["clip"], interpolate_gaps=True)
    assert report.gaps_filled == [{"mocap_frame": 25, "frames": 10, "method": "slerp", "output_frame": 0}]
    th = np.asarray(json.loads((out / "smplfull.json").read_text())["000000"]["annots"][0]["Th"][0])
    t = (S0 - 24) / (35 - 24)
    ref = (1 - t) * np.asarray(frames["000024"]["annots"][0]["Th"][0]) + t * np.asarray(
        frames["000035"]["annots"][0]["Th"][0]
    )
    np.testing.assert_allclose(th, ref, atol=1e-12)
    # The dancer only appears at frame 34: the 4 frames from S0 on hold frame 34.
    mocap = _write_frames(tmp_path / "b", frames, range(34, n))
    for k in range(34):
        (mocap / f"{k:06d}.json").write_text("[]", encoding="utf-8")
    out = tmp_path / "raw" / "Songs_New" / "Late"
    with pytest.raises(IngestError, match=r"missing in mocap frames 30\.\.33 \(4 frames"):
        ingest_song(out, media["lrc"], mocap, video=media["clip"])
    report = ingest_song(out, media["lrc"], mocap, video=media["clip"], interpolate_gaps=True)
    assert report.gaps_filled == [{"mocap_frame": 30, "frames": 4, "method": "hold", "output_frame": 0}]
    written = json.loads((out / "smplfull.json").read_text())
    for f in range(5):
        assert written[f"{f:06d}"]["annots"][0]["Th"] == frames["000034"]["annots"][0]["Th"]
