"""Exporters: BVH, glTF, npz, EasyMocap JSON, MP4 and the ``justlmd export`` command."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset.core.lyrics import LyricLine
from justlmd.lmd_dataset.core.motion import Motion
from justlmd.lmd_dataset.core.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, REST_OFFSETS
from justlmd.pipelines.export.bvh import BVH_ROTATION_ORDER, BvhFormatError, read_bvh, write_bvh
from justlmd.pipelines.export.gltf import glb_node_count, write_glb

MM = 1e-3
needs_ffmpeg = pytest.mark.skipif(
    shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None, reason="no ffmpeg"
)


def make_dance(T: int = 60, fps: float = 30.0, seed: int = 0, amplitude: float = 0.5) -> Motion:
    """A smooth, clearly moving test dance: per-joint sums of sinusoids, a turning, walking root."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / fps
    freq = rng.uniform(0.3, 1.5, size=(NUM_JOINTS, 3, 2))
    phase = rng.uniform(0, 2 * np.pi, size=(NUM_JOINTS, 3, 2))
    poses = amplitude * np.sin(2 * np.pi * freq[None, ..., 0] * t[:, None, None] + phase[None, ..., 0])
    poses += 0.5 * amplitude * np.sin(2 * np.pi * freq[None, ..., 1] * t[:, None, None] + phase[None, ..., 1])
    poses[:, 0] = 0.1 * poses[:, 0]
    poses[:, 0, 1] = 2 * np.pi * t / 4.0  # one full turn every 4 s: exercises Euler unwrapping
    trans = np.stack(
        [
            0.6 * np.sin(2 * np.pi * t / 3),
            0.9 + 0.04 * np.sin(4 * np.pi * t),
            0.4 * np.cos(2 * np.pi * t / 5),
        ],
        -1,
    )
    return Motion(poses=poses.reshape(T, 72), trans=trans, fps=fps)


def folder_listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ------------------------------------------------------------------------------------------------
# BVH


def test_bvh_structure_and_own_reader_round_trip(tmp_path: Path) -> None:
    m = make_dance(45)
    path = write_bvh(tmp_path / "d.bvh", m)
    bvh = read_bvh(path)
    assert sorted(bvh.names) == sorted(JOINT_NAMES)
    assert len(bvh.names) == NUM_JOINTS
    # the tree is the SMPL tree
    for j, name in enumerate(bvh.names):
        smpl = JOINT_NAMES.index(name)
        parent = JOINT_NAMES[PARENTS[smpl]] if PARENTS[smpl] >= 0 else None
        assert (bvh.names[bvh.parents[j]] if bvh.parents[j] >= 0 else None) == parent
    assert bvh.channels[0] == ["Xposition", "Yposition", "Zposition"] + [
        f"{a}rotation" for a in BVH_ROTATION_ORDER
    ]
    assert all(c == [f"{a}rotation" for a in BVH_ROTATION_ORDER] for c in bvh.channels[1:])
    assert bvh.num_frames == 45
    assert bvh.frame_time == pytest.approx(1 / 30, abs=1e-8)
    # end sites on exactly the five leaves; offsets are the rest offsets in centimetres
    leaves = {JOINT_NAMES[j] for j in range(NUM_JOINTS) if j not in PARENTS}
    assert {bvh.names[j] for j in bvh.end_sites} == leaves
    for j, name in enumerate(bvh.names):
        if name != "pelvis":
            np.testing.assert_allclose(bvh.offsets[j], REST_OFFSETS[JOINT_NAMES.index(name)] * 100, atol=1e-5)
    assert bvh.unit_scale() == 100.0

    order = [bvh.names.index(n) for n in JOINT_NAMES]
    joints = bvh.joint_positions()[:, order] / 100.0
    assert np.abs(joints - m.joints()).max() < MM
    back = bvh.to_motion()
    assert back.num_frames == 45 and back.fps == pytest.approx(30.0)
    assert np.abs(back.joints() - m.joints()).max() < MM


def test_bvh_read_with_bvhio_forward_kinematics(tmp_path: Path) -> None:
    bvhio = pytest.importorskip("bvhio")
    m = make_dance(40, seed=3, amplitude=0.9)
    path = write_bvh(tmp_path / "d.bvh", m)
    container = bvhio.readAsBvh(str(path))
    assert container.FrameCount == 40
    assert container.FrameTime == pytest.approx(1 / 30, abs=1e-8)
    root = bvhio.readAsHierarchy(str(path))
    names = [joint.Name for joint, _, _ in root.layout()]
    assert sorted(names) == sorted(JOINT_NAMES)
    ref = m.joints()
    for k in (0, 13, 39):
        root.loadPose(k)
        world = {joint.Name: np.array(joint.PositionWorld) for joint, _, _ in root.layout()}
        pos = np.stack([world[n] for n in JOINT_NAMES]) / 100.0
        assert np.abs(pos - ref[k]).max() < MM, f"frame {k}"


def test_bvh_metres_and_euler_continuity(tmp_path: Path) -> None:
    m = make_dance(150)  # the root turns 450 degrees about y
    path = write_bvh(tmp_path / "m.bvh", m, units="m")
    bvh = read_bvh(path)
    assert bvh.unit_scale() == 1.0
    np.testing.assert_allclose(bvh.values[:, :3], m.trans, atol=1e-5)
    order = [bvh.names.index(n) for n in JOINT_NAMES]
    assert np.abs(bvh.joint_positions()[:, order] - m.joints()).max() < MM
    # no +-360 (or branch) jumps between frames in any rotation channel
    steps = np.abs(np.diff(bvh.values[:, 3:], axis=0))
    assert steps.max() < 30.0
    # the unwrapped root yaw really covers the full turn
    assert np.ptp(bvh.values[:, 3:6]) > 360.0


def test_bvh_gimbal_pose_round_trip(tmp_path: Path) -> None:
    # middle (X) angle of the ZXY order passing through +-90 degrees
    T = 31
    poses = np.zeros((T, NUM_JOINTS, 3))
    poses[:, 0, 0] = np.linspace(-np.pi * 0.6, np.pi * 0.6, T)
    poses[:, 18, 0] = np.pi / 2
    poses[:, 18, 2] = 0.3
    m = Motion(poses=poses.reshape(T, 72), trans=np.tile([0.0, 0.9, 0.0], (T, 1)))
    bvh = read_bvh(write_bvh(tmp_path / "g.bvh", m))
    assert np.abs(bvh.to_motion().joints() - m.joints()).max() < MM


def test_bvh_to_motion_rejects_other_skeletons(tmp_path: Path) -> None:
    text = (
        write_bvh(tmp_path / "ok.bvh", make_dance(3)).read_text().replace("JOINT l_knee", "JOINT knee_left")
    )
    (tmp_path / "other.bvh").write_text(text)
    bvh = read_bvh(tmp_path / "other.bvh")
    assert "knee_left" in bvh.names and bvh.joint_positions().shape == (3, NUM_JOINTS, 3)
    with pytest.raises(BvhFormatError, match=r"missing joints \['l_knee'\]"):
        bvh.to_motion()


def test_read_bvh_errors_name_the_line(tmp_path: Path) -> None:
    good = write_bvh(tmp_path / "ok.bvh", make_dance(5)).read_text()
    bad = tmp_path / "bad.bvh"
    bad.write_text(good.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation", 1))
    with pytest.raises(BvhFormatError, match=r"bad\.bvh:\d+: unknown channel 'Wrotation'"):
        read_bvh(bad)
    lines = good.splitlines()
    lines[-1] = lines[-1] + " 1.0"
    bad.write_text("\n".join(lines))
    with pytest.raises(BvhFormatError, match=r":149: frame 4 has 76 values, expected 75"):
        read_bvh(bad)
    with pytest.raises(FileNotFoundError):
        read_bvh(tmp_path / "missing.bvh")


# ------------------------------------------------------------------------------------------------
# glTF


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _read_accessor(gltf, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc.type]
    dtype = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}[acc.componentType]
    arr = np.frombuffer(blob, dtype, acc.count * width, view.byteOffset + (acc.byteOffset or 0))
    return arr.reshape(acc.count, width)


def test_glb_structure_and_sampled_joints(tmp_path: Path) -> None:
    gl = pytest.importorskip("pygltflib")
    m = make_dance(50, seed=1, amplitude=0.8)
    path = write_glb(tmp_path / "d.glb", m)
    assert path.read_bytes()[:4] == b"glTF"
    g = gl.GLTF2().load(str(path))
    blob = g.binary_blob()
    assert len(g.nodes) == glb_node_count() == 50
    names = [n.name for n in g.nodes]
    joint_nodes = [names.index(n) for n in JOINT_NAMES]
    assert len(g.animations) == 1
    anim = g.animations[0]
    assert len(anim.channels) == NUM_JOINTS + 1
    targets = sorted((g.nodes[c.target.node].name, c.target.path) for c in anim.channels)
    assert targets == sorted([(n, "rotation") for n in JOINT_NAMES] + [("pelvis", "translation")])
    assert all(s.interpolation == "LINEAR" for s in anim.samplers)
    times = _read_accessor(g, blob, anim.samplers[0].input)[:, 0]
    assert len(times) == 50
    assert times.max() == pytest.approx(49 / 30, abs=1e-6)
    assert g.accessors[anim.samplers[0].input].max[0] == pytest.approx(49 / 30, abs=1e-6)
    np.testing.assert_allclose(np.diff(times), 1 / 30, atol=1e-6)
    # every mesh is attached somewhere in the scene
    assert {n.mesh for n in g.nodes if n.mesh is not None} == set(range(len(g.meshes)))

    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    outputs = {
        (c.target.node, c.target.path): _read_accessor(g, blob, anim.samplers[c.sampler].output)
        for c in anim.channels
    }
    ref = m.joints()
    for k in (0, 21, 49):
        pos = np.stack([_node_world(g, outputs, parent, i, k)[:3, 3] for i in joint_nodes])
        assert np.abs(pos - ref[k]).max() < MM, f"frame {k}"


def _node_world(g, outputs: dict, parent: dict, i: int, k: int) -> np.ndarray:
    """World matrix of node ``i`` at keyframe ``k``: animated T/R where a channel exists, else the node's."""
    node = g.nodes[i]
    t = (
        outputs[(i, "translation")][k]
        if (i, "translation") in outputs
        else (node.translation or [0.0, 0.0, 0.0])
    )
    r = outputs[(i, "rotation")][k] if (i, "rotation") in outputs else (node.rotation or [0.0, 0.0, 0.0, 1.0])
    mat = np.eye(4)
    mat[:3, :3] = _quat_matrix(np.asarray(r, float)) * np.asarray(node.scale or [1.0, 1.0, 1.0], float)
    mat[:3, 3] = t
    return _node_world(g, outputs, parent, parent[i], k) @ mat if i in parent else mat


def test_glb_mannequin_body(tmp_path: Path) -> None:
    gl = pytest.importorskip("pygltflib")
    pytest.importorskip("mannequin")
    m = make_dance(20, seed=5)
    g = gl.GLTF2().load(str(write_glb(tmp_path / "b.glb", m, body="mannequin")))
    blob = g.binary_blob()
    assert len(g.nodes) == glb_node_count(body="mannequin") == 48
    names = [n.name for n in g.nodes]
    parts = [n for n in g.nodes if n.name.startswith("body_")]
    assert len(parts) == 22 and all(p.mesh is not None for p in parts)
    anim = g.animations[0]
    assert len(anim.channels) == NUM_JOINTS + 1
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    outputs = {
        (c.target.node, c.target.path): _read_accessor(g, blob, anim.samplers[c.sampler].output)
        for c in anim.channels
    }
    k = 12
    ref = m.joints()[k]
    pos = np.stack([_node_world(g, outputs, parent, names.index(n), k)[:3, 3] for n in JOINT_NAMES])
    assert np.abs(pos - ref).max() < MM
    # the head part sits around the head joint, the left shin part between left knee and ankle
    for part, lo_j, hi_j in (("body_head", "head", "head"), ("body_l_knee", "l_knee", "l_ankle")):
        i = names.index(part)
        prim = g.meshes[g.nodes[i].mesh].primitives[0]
        local = _read_accessor(g, blob, prim.attributes.POSITION).astype(np.float64)
        world = _node_world(g, outputs, parent, i, k)
        centre = (world[:3, :3] @ local.mean(0)) + world[:3, 3]
        mid = 0.5 * (ref[JOINT_NAMES.index(lo_j)] + ref[JOINT_NAMES.index(hi_j)])
        assert np.linalg.norm(centre - mid) < 0.15, part


def test_glb_without_floor(tmp_path: Path) -> None:
    gl = pytest.importorskip("pygltflib")
    g = gl.GLTF2().load(str(write_glb(tmp_path / "n.glb", make_dance(3), floor=False)))
    assert len(g.nodes) == glb_node_count(floor=False)
    assert "floor" not in [n.name for n in g.nodes]


# ------------------------------------------------------------------------------------------------
# npz / EasyMocap JSON


def test_npz_round_trip_aist_keys(tmp_path: Path) -> None:
    m = make_dance(20)
    path = m.save_npz(tmp_path / "d.npz")
    with np.load(path) as data:
        assert data["smpl_poses"].shape == (20, 72)
        assert data["smpl_trans"].shape == (20, 3)
        assert float(data["fps"]) == 30.0
    back = Motion.load(path)
    assert np.abs(back.joints() - m.joints()).max() < 1e-6


def test_json_round_trip_same_joints(tmp_path: Path) -> None:
    from justlmd.lmd_dataset.core.easymocap import canonicalize, load_smplfull, write_smplfull
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion

    raw = make_dance(60, seed=2)
    poses, trans, _ = canonicalize(raw.poses, raw.trans)
    m = Motion(poses=poses, trans=trans)
    path = write_smplfull(tmp_path / "smplfull.json", m)
    data = json.loads(path.read_text())
    assert list(data)[:2] == ["000000", "000001"] and len(data) == 60
    assert set(data["000000"]["annots"][0]) >= {"poses", "Rh", "Th", "shapes"}
    back = smplfit_to_motion(load_smplfull(path))
    assert np.abs(back.joints() - m.joints()).max() < MM


def test_json_round_trip_real_sample(tmp_path: Path, sample_motion_songs: list[Path]) -> None:
    from justlmd.lmd_dataset.core.easymocap import load_smplfull, write_smplfull
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion

    song = sample_motion_songs[0]
    src = next(iter(sorted(song.glob("**/smplfull.json"))))
    m = smplfit_to_motion(load_smplfull(src)).slice(0, 90)
    # canonical form is per sequence: re-canonicalising a slice moves it, so compare the full-file
    # route through our writer on a canonical slice
    from justlmd.lmd_dataset.core.easymocap import canonicalize

    poses, trans, _ = canonicalize(m.poses, m.trans)
    m = Motion(poses=poses, trans=trans, betas=m.betas)
    back = smplfit_to_motion(load_smplfull(write_smplfull(tmp_path / "s.json", m)))
    assert np.abs(back.joints() - m.joints()).max() < MM


# ------------------------------------------------------------------------------------------------
# video


def _probe(path: Path) -> dict:
    out = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-show_streams",
            "-show_format",
            "-of",
            "json",
            str(path),
        ],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)


def _decode(path: Path, width: int, height: int) -> np.ndarray:
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"],
        check=True,
        capture_output=True,
    ).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)


def _tone(seconds: float, sr: int = 16000) -> tuple[np.ndarray, int]:
    t = np.arange(int(seconds * sr)) / sr
    return (0.2 * np.sin(2 * np.pi * 330 * t)).astype(np.float32), sr


@needs_ffmpeg
def test_video_streams_frames_and_duration(tmp_path: Path) -> None:
    from justlmd.pipelines.export.video import render_video

    m = make_dance(60)
    lyrics = [LyricLine("hello there", 0.5, 1.5), LyricLine("second line", 1.5, 2.6)]
    path = render_video(
        tmp_path / "v.mp4", m, audio=_tone(4.0), lyrics=lyrics, audio_offset=0.5, width=160, height=120
    )
    info = _probe(path)
    video = [s for s in info["streams"] if s["codec_type"] == "video"]
    audio = [s for s in info["streams"] if s["codec_type"] == "audio"]
    assert len(video) == 1 and len(audio) == 1
    assert video[0]["codec_name"] == "h264" and video[0]["pix_fmt"] == "yuv420p"
    assert (video[0]["width"], video[0]["height"]) == (160, 120)
    assert int(video[0]["nb_read_frames"]) == 60
    assert video[0]["r_frame_rate"] == "30/1"
    assert float(video[0]["duration"]) == pytest.approx(2.0, abs=1e-3)
    assert audio[0]["codec_name"] == "aac"
    assert float(audio[0]["duration"]) == pytest.approx(2.0, abs=0.05)
    assert float(info["format"]["duration"]) == pytest.approx(2.0, abs=0.05)
    assert folder_listing(tmp_path) == ["v.mp4"]


@needs_ffmpeg
def test_video_frame_k_shows_motion_frame_k(tmp_path: Path) -> None:
    from justlmd.pipelines.export.video import render_frame, render_video

    m = make_dance(45, amplitude=0.8)
    path = render_video(tmp_path / "v.mp4", m, width=160, height=120)
    frames = _decode(path, 160, 120).astype(np.int16)
    assert frames.shape[0] == 45
    # the moving dancer makes frames half a second apart clearly different
    assert np.abs(frames[10] - frames[25]).mean() > 1.0
    for k in (5, 20, 40):
        diffs = [
            np.abs(frames[k] - np.asarray(render_frame(m, j, width=160, height=120), np.int16)).mean()
            for j in (k - 1, k, k + 1)
        ]
        assert int(np.argmin(diffs)) == 1, (k, diffs)


def test_video_caption_follows_lyric_timing() -> None:
    from justlmd.pipelines.export.video import render_frame

    m = make_dance(40)
    lines = [LyricLine("caption here", 0.5, 1.0)]  # song time

    def caption_band(k: int, offset: float) -> float:
        kw = dict(width=160, height=120, audio_offset=offset)
        with_l = np.asarray(render_frame(m, k, lyrics=lines, **kw), np.int16)
        without = np.asarray(render_frame(m, k, **kw), np.int16)
        return float(np.abs(with_l - without)[90:].mean())

    assert caption_band(20, 0.0) > 1.0  # 0.667 s: the line is sung
    assert caption_band(5, 0.0) == 0.0  # 0.167 s: before it
    assert caption_band(5, 0.5) > 1.0  # frame 5 is song time 0.667 s when the motion starts at 0.5 s
    assert caption_band(35, 0.0) == 0.0  # 1.167 s: after it


@needs_ffmpeg
def test_video_of_a_song_span_shows_song_time_in_captions_and_clock(tmp_path: Path) -> None:
    """The demo hands the video a decoded span of the song (from 10 s before the dance): the
    captions and the corner clock must still follow song time, not the span's."""
    from justlmd.pipelines.export.video import render_frame, render_video

    m = make_dance(30)
    lines = [LyricLine("early line", 0.0, 12.0), LyricLine("late line", 30.0, 40.0)]  # song time
    kw = dict(width=160, height=120, lyrics=lines)
    path = render_video(tmp_path / "span.mp4", m, audio=_tone(12.0), audio_offset=10.0, song_start=30.0, **kw)
    frames = _decode(path, 160, 120).astype(np.int16)
    at_30 = np.asarray(render_frame(m, 5, audio_offset=30.0, **kw), np.int16)  # song time 30.17 s
    at_10 = np.asarray(render_frame(m, 5, audio_offset=10.0, **kw), np.int16)  # what the span's clock says
    assert np.abs(at_30 - at_10).mean() > 0.5  # different caption and clock
    assert np.abs(frames[5] - at_30).mean() < np.abs(frames[5] - at_10).mean()


def test_audio_segment_pads_before_the_song() -> None:
    from justlmd.pipelines.export.video import _audio_segment

    seg = _audio_segment(np.ones((100, 2), np.float32), 100, "song", -0.2, 1.0, 30.0)
    assert seg.shape == (100, 2)
    assert (seg[:20] == 0).all() and (seg[20:] == 1).all()
    with pytest.raises(ValueError, match="song is 1.000 s long"):
        _audio_segment(np.ones((100, 1), np.float32), 100, "song", 0.1, 1.0, 30.0)


@needs_ffmpeg
def test_video_mannequin_style(tmp_path: Path) -> None:
    pytest.importorskip("mannequin")
    from justlmd.pipelines.export.video import render_video

    m = make_dance(30, amplitude=0.8)
    path = render_video(tmp_path / "b.mp4", m, width=128, height=96, style="mannequin")
    frames = _decode(path, 128, 96).astype(np.int16)
    assert frames.shape[0] == 30
    assert np.abs(frames[5] - frames[20]).mean() > 1.0
    with pytest.raises(ValueError, match="unknown render style"):
        render_video(tmp_path / "c.mp4", m, style="cartoon")
    assert folder_listing(tmp_path) == ["b.mp4"]


@needs_ffmpeg
def test_video_audio_is_cut_at_the_offset(tmp_path: Path) -> None:
    from justlmd.pipelines.export.video import render_video

    sr = 18000  # the JustLMD release rate, which AAC cannot store: it is resampled to 48 kHz
    audio = np.zeros(int(3.0 * sr), np.float32)
    audio[int(1.0 * sr) : int(1.2 * sr)] = 0.5  # a burst at song time 1.0 s
    path = render_video(
        tmp_path / "v.mp4", make_dance(30), audio=(audio, sr), audio_offset=0.6, width=64, height=48
    )
    pcm = subprocess.run(
        [
            "ffmpeg",
            "-v",
            "error",
            "-i",
            str(path),
            "-vn",
            "-f",
            "f32le",
            "-ac",
            "1",
            "-ar",
            str(sr),
            "pipe:1",
        ],
        check=True,
        capture_output=True,
    ).stdout
    y = np.abs(np.frombuffer(pcm, np.float32))
    onset = np.argmax(y > 0.1) / sr
    assert onset == pytest.approx(0.4, abs=0.03)  # song 1.0 s plays at video 0.4 s
    audio_stream = [st for st in _probe(path)["streams"] if st["codec_type"] == "audio"][0]
    assert audio_stream["sample_rate"] == "48000"


@needs_ffmpeg
def test_video_errors_leave_nothing_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from justlmd.pipelines.export import video

    m = make_dance(60)
    with pytest.raises(ValueError, match=r"2\.000 s of audio from offset 0\.500 s"):
        video.render_video(tmp_path / "v.mp4", m, audio=_tone(2.0), audio_offset=0.5, width=64, height=48)
    assert folder_listing(tmp_path) == []
    with pytest.raises(ValueError, match="even"):
        video.render_video(tmp_path / "v.mp4", m, width=65, height=48)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(PermissionError):
        video.render_video(blocker / "v.mp4", m, width=64, height=48)

    # a failure half-way through rendering removes the partial mp4 and kills ffmpeg
    original = video._Renderer.frame

    def failing(self, k, *args):
        if k == 20:
            raise RuntimeError("boom")
        return original(self, k, *args)

    monkeypatch.setattr(video._Renderer, "frame", failing)
    with pytest.raises(RuntimeError, match="boom"):
        video.render_video(tmp_path / "v.mp4", m, audio=_tone(3.0), width=64, height=48)
    assert folder_listing(tmp_path) == ["file"]


# ------------------------------------------------------------------------------------------------
# CLI


def _cli(*argv: str) -> int:
    from justlmd.cli import main

    return main(["export", *argv])


def test_cli_all_formats(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    m = make_dance(30)
    src = m.save_npz(tmp_path / "dance.npz")
    for fmt in ("bvh", "glb", "json"):
        assert _cli(str(src), "--to", fmt) == 0
    assert sorted(folder_listing(tmp_path)) == ["dance.bvh", "dance.glb", "dance.npz", "dance.smplfull.json"]
    # the EasyMocap file reads back (canonicalised by the reader, so compare shape and length)
    assert Motion.load(tmp_path / "dance.smplfull.json").num_frames == 30
    # npz from the bvh we just wrote, back to the same joints
    assert _cli(str(tmp_path / "dance.bvh"), "--to", "npz", "--out", str(tmp_path / "from_bvh.npz")) == 0
    assert np.abs(Motion.load(tmp_path / "from_bvh.npz").joints() - m.joints()).max() < MM
    assert "wrote" in capsys.readouterr().out


@needs_ffmpeg
def test_cli_mp4_with_audio_and_lyrics(tmp_path: Path) -> None:
    import soundfile as sf

    src = make_dance(30).save_npz(tmp_path / "dance.npz")
    sf.write(tmp_path / "song.wav", _tone(4.0)[0], 16000)
    (tmp_path / "song.lrc").write_text("[00:01.00] first line\n[00:02.00] second line\n[00:03.50] end\n")
    out = tmp_path / "out" / "d.mp4"
    rc = _cli(str(src), "--to", "mp4", "--out", str(out), "--audio", str(tmp_path / "song.wav"),
              "--lyrics", str(tmp_path / "song.lrc"), "--audio-offset", "first-lyric", "--width", "96", "--height", "64")  # fmt: skip
    assert rc == 0
    info = _probe(out)
    assert sorted(s["codec_name"] for s in info["streams"]) == ["aac", "h264"]


@needs_ffmpeg
def test_cli_errors_are_clean(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import soundfile as sf

    src = make_dance(90).save_npz(tmp_path / "dance.npz")
    sf.write(tmp_path / "short.wav", _tone(2.0)[0], 16000)
    rc = _cli(
        str(src), "--to", "mp4", "--audio", str(tmp_path / "short.wav"), "--width", "64", "--height", "48"
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "short.wav is 2.000 s long but the motion needs 3.000 s" in err
    assert folder_listing(tmp_path) == ["dance.npz", "short.wav"]
    assert _cli(str(src), "--to", "bvh", "--audio", str(tmp_path / "short.wav")) == 2
    assert "only apply to --to mp4" in capsys.readouterr().err
    assert _cli(str(src), "--to", "npz") == 2  # would overwrite its input
    assert _cli(str(tmp_path / "nope.npz"), "--to", "bvh") == 2
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _cli(str(src), "--to", "glb", "--out", str(blocker / "x.glb")) == 2
    assert folder_listing(tmp_path) == ["dance.npz", "file", "short.wav"]


# ------------------------------------------------------------------------------------------------
# what `justlmd generate` records in the npz, and per-frame progress


def _audio_onset(path: Path, sr: int) -> float:
    """Video time (s) at which the muxed audio first gets loud."""
    pcm = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", str(path), "-vn", "-f", "f32le", "-ac", "1", "-ar", str(sr), "pipe:1"],
        check=True, capture_output=True,
    ).stdout  # fmt: skip
    return float(np.argmax(np.abs(np.frombuffer(pcm, np.float32)) > 0.1) / sr)


def test_npz_metadata_round_trip_keeps_aist_keys(tmp_path: Path) -> None:
    from justlmd.lmd_dataset.core.motion import NPZ_METADATA_KEY, read_npz_metadata

    m = make_dance(30)
    meta = {
        "audio_start": 20.0,
        "duration": 1.0,
        "fps": 30.0,
        "lyrics": [LyricLine("hi", 20.2, 20.8).to_dict()],
    }
    path = m.save_npz(tmp_path / "d.npz", metadata=meta)
    with np.load(path, allow_pickle=False) as data:  # an AIST++ reader needs no pickle
        assert {"smpl_poses", "smpl_trans", "smpl_scaling", "fps"} <= set(data.files)
        assert data[NPZ_METADATA_KEY].dtype.kind == "U"
    assert read_npz_metadata(path) == meta
    np.testing.assert_array_equal(Motion.load(path).poses, m.poses)
    assert read_npz_metadata(m.save_npz(tmp_path / "plain.npz")) == {}  # an AIST++-style file
    with pytest.raises(ValueError, match="JSON"):
        m.save_npz(tmp_path / "bad.npz", metadata={"audio_start": float("nan")})
    assert not (tmp_path / "bad.npz").exists()
    np.savez(
        tmp_path / "broken.npz", smpl_poses=m.poses, smpl_trans=m.trans, justlmd_metadata=np.array("{oops")
    )
    with pytest.raises(ValueError, match=r"broken\.npz: the key 'justlmd_metadata' is not valid JSON"):
        read_npz_metadata(tmp_path / "broken.npz")


@needs_ffmpeg
def test_cli_mp4_plays_the_excerpt_recorded_in_the_npz(tmp_path: Path, capsys, monkeypatch) -> None:
    """The README flow: generate --start 20 ... then export --audio song: the song must play from
    20 s (recorded in the npz) with the recorded lyrics as captions; --audio-offset overrides."""
    import soundfile as sf

    sr = 16000
    song = np.zeros(int(4.0 * sr), np.float32)
    song[int(2.0 * sr) : int(2.2 * sr)] = 0.5  # a burst at song time 2.0 s
    sf.write(tmp_path / "song.wav", song, sr)
    lines = [LyricLine("in the excerpt", 1.8, 2.4)]
    meta = {"audio_start": 1.5, "duration": 1.0, "fps": 30.0, "lyrics": [ln.to_dict() for ln in lines]}
    src = make_dance(30).save_npz(tmp_path / "d.npz", metadata=meta)
    common = ("--audio", str(tmp_path / "song.wav"), "--width", "64", "--height", "48")
    assert _cli(str(src), "--to", "mp4", "--out", str(tmp_path / "a.mp4"), *common) == 0
    assert "song from 1.50 s as recorded in d.npz" in capsys.readouterr().out
    assert _audio_onset(tmp_path / "a.mp4", sr) == pytest.approx(0.5, abs=0.03)  # 2.0 s - 1.5 s
    assert (
        _cli(str(src), "--to", "mp4", "--out", str(tmp_path / "b.mp4"), "--audio-offset", "1.8", *common) == 0
    )
    assert _audio_onset(tmp_path / "b.mp4", sr) == pytest.approx(0.2, abs=0.03)

    # captions: the recorded lyrics, at the recorded offset (unless --lyrics is given)
    from justlmd.pipelines.export import video

    seen = []
    monkeypatch.setattr(video, "render_video", lambda out, motion, **kw: seen.append(kw) or Path(out))
    assert _cli(str(src), "--to", "mp4", "--out", str(tmp_path / "c.mp4")) == 0
    assert seen[-1]["audio_offset"] == 1.5 and seen[-1]["lyrics"] == lines
    (tmp_path / "other.lrc").write_text("[00:01.60] from the file\n")
    assert (
        _cli(
            str(src), "--to", "mp4", "--out", str(tmp_path / "c.mp4"), "--lyrics", str(tmp_path / "other.lrc")
        )
        == 0
    )
    assert [ln.text for ln in seen[-1]["lyrics"]] == ["from the file"] and seen[-1]["audio_offset"] == 1.5
    plain = make_dance(30).save_npz(tmp_path / "plain.npz")  # no metadata: frame 0 is song time 0
    assert _cli(str(plain), "--to", "mp4", "--out", str(tmp_path / "c.mp4")) == 0
    assert seen[-1]["audio_offset"] == 0.0 and seen[-1]["lyrics"] is None

    # npz -> npz keeps the metadata; other formats refuse --audio-offset
    assert _cli(str(src), "--to", "npz", "--out", str(tmp_path / "copy.npz")) == 0
    from justlmd.lmd_dataset.core.motion import read_npz_metadata

    assert read_npz_metadata(tmp_path / "copy.npz") == meta
    assert _cli(str(src), "--to", "bvh", "--audio-offset", "2") == 2
    assert "--audio-offset only apply to --to mp4" in capsys.readouterr().err
    assert _cli(str(src), "--to", "npz", "--out", "/proc/x.npz") == 2  # refused up front, by its name
    err = capsys.readouterr().err
    assert "cannot write /proc/x.npz" in err and ".x." not in err


REFERENCE_FRAMES = Path(__file__).parent / "data" / "render_reference"


def _reference_scene() -> tuple[Motion, list[LyricLine]]:
    """The dance and lyrics the reference frames in tests/data/render_reference show."""
    lyrics = [LyricLine("we keep on dancing through the night", 0.3, 1.2), LyricLine("second line", 1.4, 2.0)]
    return make_dance(60, amplitude=0.8), lyrics


@pytest.mark.parametrize("style", ["stick", "mannequin"])
@pytest.mark.parametrize("k", [15, 50])
def test_video_frames_match_the_pil_reference(style: str, k: int) -> None:
    """Frames of the numba rasteriser against frames the PIL renderer drew (commit fef435d).

    The reference PNGs (320x240, supersample 2, caption and counter on) were rendered by
    ``render_frame`` before the rasteriser replaced PIL's drawing. Tolerance, on 0-255 levels:
    mean |difference| < 2 (2/255) and 99th percentile < 16 (16/255). Measured when they were
    made: mean 0.003-0.018, 99th percentile 0, at most 105 of 76 800 pixels differing at all
    (edge pixels of ellipses and triangle corners, where the two rasterisers round differently).
    """
    if style == "mannequin":
        pytest.importorskip("mannequin")
    from PIL import Image

    from justlmd.pipelines.export.video import render_frame

    motion, lyrics = _reference_scene()
    ref = np.asarray(Image.open(REFERENCE_FRAMES / f"{style}_320x240_f{k}.png").convert("RGB"), np.int16)
    new = np.asarray(render_frame(motion, k, lyrics=lyrics, width=320, height=240, style=style), np.int16)
    assert new.shape == ref.shape == (240, 320, 3)
    diff = np.abs(new - ref)
    assert diff.mean() < 2.0, diff.mean()
    assert np.percentile(diff, 99) < 16.0, np.percentile(diff, 99)


def test_video_yuv_matches_ffmpeg_conversion() -> None:
    """The renderer's own RGB -> YUV 4:2:0 (what it pipes to libx264) agrees with ffmpeg's rgb24 ->
    yuv420p on a rendered frame: luma within 1 level; chroma, which ffmpeg filters with a wider kernel
    than the 2 x 2 mean, differs only along edges (99th percentile <= 3 levels, mean < 0.5). Flat
    colours convert identically."""
    if shutil.which("ffmpeg") is None:
        pytest.skip("no ffmpeg")
    from justlmd.pipelines.export import _raster
    from justlmd.pipelines.export.video import render_frame

    motion, lyrics = _reference_scene()
    rgb = np.asarray(render_frame(motion, 15, lyrics=lyrics, width=320, height=240))
    mine = np.empty(320 * 240 * 3 // 2, np.uint8)
    _raster.rgb_to_yuv420(rgb, mine, 0, 240)
    ref = np.frombuffer(
        subprocess.run(
            ["ffmpeg", "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", "320x240", "-i", "pipe:0",
             "-pix_fmt", "yuv420p", "-f", "rawvideo", "pipe:1"],
            input=rgb.tobytes(), capture_output=True, check=True,
        ).stdout,
        np.uint8,
    )  # fmt: skip
    diff = np.abs(mine.astype(np.int16) - ref)
    n = 320 * 240
    assert diff[:n].max() <= 1
    assert np.percentile(diff[n:], 99) <= 3 and diff[n:].mean() < 0.5


def test_video_yuv_rows_of_the_fused_pass_equal_the_plain_conversion() -> None:
    from justlmd.pipelines.export import video

    motion, lyrics = _reference_scene()
    r = video._make_renderer(motion, 160, 120, lyrics, 0.0, "stick", 2, None)
    yuv = np.empty(160 * 120 * 3 // 2, np.uint8)
    rgb = r.frame(20, yuv)
    ref = np.empty_like(yuv)
    video._raster.rgb_to_yuv420(rgb, ref, 0, 120)
    assert np.array_equal(yuv, ref)
    assert np.array_equal(rgb, r.frame(20))


@pytest.mark.parametrize("style", ["stick", "mannequin"])
def test_video_sky_rows_are_skipped_exactly(style: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows above the floor hold only the gradient and the dancer: the renderer draws and filters
    them only where the dancer is. The frames are the same as with every row processed."""
    if style == "mannequin":
        pytest.importorskip("mannequin")
    from justlmd.pipelines.export import video

    motion = make_dance(90, amplitude=0.8)
    r = video._make_renderer(motion, 320, 240, None, 0.0, style, 2, None)
    yuv = np.empty(320 * 240 * 3 // 2, np.uint8)
    frames = [(r.frame(k, yuv).copy(), yuv.copy()) for k in range(0, 90, 7)]
    assert any(r._sky(k, r._floor_polygon(k), [])[0] > 0 for k in range(0, 90, 7))
    monkeypatch.setattr(video._Renderer, "_sky", lambda self, *a: (0, 0, -1))
    for (rgb, planes), k in zip(frames, range(0, 90, 7)):
        assert np.array_equal(r.frame(k, yuv), rgb), k
        assert np.array_equal(yuv, planes), k


@needs_ffmpeg
def test_video_reports_per_frame_progress(tmp_path: Path) -> None:
    from justlmd.pipelines.export.video import render_video

    calls: list[tuple[int, int]] = []
    render_video(
        tmp_path / "v.mp4", make_dance(12), width=64, height=48, progress=lambda d, t: calls.append((d, t))
    )
    assert calls == [(k, 12) for k in range(1, 13)]


@needs_ffmpeg
def test_video_dual_mono_audio_is_stored_once_and_stereo_kept(tmp_path: Path) -> None:
    """The song is encoded in its own ffmpeg beside the drawing and muxed afterwards: a stereo file
    whose channels are identical is stored as mono (the same sound), real stereo stays stereo,
    and the progress callback is still called once per frame in order."""
    from justlmd.pipelines.export.video import render_video

    mono, sr = _tone(2.0)
    other = np.roll(mono, 37)
    for name, audio, channels in (
        ("dual", np.stack([mono, mono], 1), 1),
        ("st", np.stack([mono, other], 1), 2),
    ):
        calls: list[tuple[int, int]] = []
        path = render_video(
            tmp_path / f"{name}.mp4", make_dance(30), audio=(audio, sr), width=64, height=48,
            progress=lambda d, t, calls=calls: calls.append((d, t)),
        )  # fmt: skip
        streams = _probe(path)["streams"]
        a = [st for st in streams if st["codec_type"] == "audio"][0]
        v = [st for st in streams if st["codec_type"] == "video"][0]
        assert a["channels"] == channels and a["codec_name"] == "aac"
        assert int(v["nb_read_frames"]) == 30
        assert float(a["duration"]) == pytest.approx(1.0, abs=0.05)
        assert calls == [(k, 30) for k in range(1, 31)]
    assert folder_listing(tmp_path) == ["dual.mp4", "st.mp4"]
