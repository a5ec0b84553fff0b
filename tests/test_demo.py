"""The Gradio demo (``demo/``): its functions called directly, the launched app driven through
``gradio_client``, and a short load test (8 concurrent requests against a queue of 4).

The model is the bundled one when ``pipelines/pretrained/lmd-synth-tiny`` exists, otherwise a
tiny random stand-in pipeline saved to a temporary folder (an ``LMDDenoiser`` of a few thousand
parameters, normalisers fitted on an LMD-Synth dance and on an example song). Every generation
uses 2-3 steps and 2-5 s of dance at 320x240, so the file runs in well under two minutes on 2 cores.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
gr = pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")
import torch  # noqa: E402

from justlmd.demo import app  # noqa: E402

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
TINY = dict(d_model=32, num_layers=2, num_heads=2, ff_dim=64, num_cond_layers=1, dropout=0.0, patch_size=3)
SMALL_VIDEO = (320, 240)
FAST = dict(
    steps=3, guidance=2.0, lyrics_guidance=1.0, seed=0, scheduler="model default", body="stick figure"
)
BAD_LRC = "[00:01.00] wave your hand now\nclap along without a stamp\n[00:04.00] point at the stars\n"


def _ffprobe_streams(path: Path) -> dict[str, dict]:
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-show_entries", "stream=codec_type,codec_name,duration", "-of", "json", str(path)],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    return {s["codec_type"]: s for s in json.loads(out)["streams"]}


def model_dir_or_stand_in(tmp_dir: Path) -> Path:
    """The bundled model, or a tiny random stand-in pipeline saved under ``tmp_dir``."""
    if (BUNDLED / "model_index.json").is_file():
        return BUNDLED
    from justlmd.lmd_dataset.core.music import load_audio, music_features
    from justlmd.lmd_dataset.normalizer import MotionNormalizer
    from justlmd.lmd_dataset.synth.generate import synthesize
    from justlmd.models import LMDDenoiser, make_scheduler
    from justlmd.pipelines.pipeline_lmd import LMDPipeline

    torch.manual_seed(0)
    denoiser = LMDDenoiser(**TINY).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():  # the zero-initialised FiLM/output layers at random: the output varies
        for name, p in denoiser.named_parameters():
            if "film" in name or "output_proj" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.05)
    motion = synthesize(seed=1, duration_s=12.0).motion
    y, sr = load_audio(app.load_examples()[0]["audio"])
    pipe = LMDPipeline(
        denoiser,
        make_scheduler("ddim"),
        MotionNormalizer(151).fit(motion.features()),
        MotionNormalizer(35).fit(music_features(y[: 10 * sr], sr)),
    )
    d = tmp_dir / "pipeline"
    pipe.save_pretrained(d)
    return d


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    return model_dir_or_stand_in(tmp_path_factory.mktemp("demo_model"))


@pytest.fixture(scope="module")
def examples() -> list[dict]:
    ex = app.load_examples()
    assert len(ex) >= 2, "demo/examples/examples.json lists the example songs (python demo/make_examples.py)"
    return ex


@pytest.fixture(scope="module")
def demo(model_dir, tmp_path_factory) -> gr.Blocks:
    return app.build_demo(
        model_dir, output_root=tmp_path_factory.mktemp("demo_out"), video_size=SMALL_VIDEO, queue_size=4
    )


@pytest.fixture(scope="module")
def runner(demo) -> app.DanceDemo:
    return demo.runner


# ------------------------------------------------------------------------------ the functions


def test_examples_are_small_synthetic_and_labelled(examples):
    total = 0
    for e in examples:
        assert e["synthetic"] is True and e["label"].startswith("synthetic")
        assert e["audio"].endswith(".flac") and "[00:" in e["lrc"]
        total += Path(e["audio"]).stat().st_size + Path(e["lyrics"]).stat().st_size
        from justlmd.lmd_dataset.core.music import load_audio

        y, sr = load_audio(e["audio"])
        assert 20.0 <= len(y) / sr <= 32.0
    assert total < 3_000_000


def test_model_loaded_once_per_process(model_dir, demo, tmp_path):
    before = dict(app._PIPELINES)
    again = app.build_demo(model_dir, output_root=tmp_path)
    assert again.runner.pipe is demo.runner.pipe is app.get_pipeline(model_dir)
    assert app._PIPELINES == before
    monkey_env = os.environ.get("JUSTLMD_MODEL")
    try:
        os.environ["JUSTLMD_MODEL"] = str(model_dir)
        assert app.resolve_model_path() == Path(model_dir).resolve()
        os.environ["JUSTLMD_MODEL"] = str(tmp_path / "nowhere")
        with pytest.raises(FileNotFoundError, match="JUSTLMD_MODEL.*model_index.json"):
            app.resolve_model_path()
    finally:
        if monkey_env is None:
            os.environ.pop("JUSTLMD_MODEL", None)
        else:
            os.environ["JUSTLMD_MODEL"] = monkey_env


class _Recorder:
    """Stands in for ``gr.Progress``: records (fraction, description) calls."""

    def __init__(self):
        self.calls: list[tuple[float, str]] = []

    def __call__(self, frac, desc=None, **kw):
        self.calls.append((float(frac), desc or ""))


def test_generate_example_writes_every_output(runner, examples):
    from PIL import Image
    from pygltflib import GLTF2

    from justlmd.lmd_dataset.core.motion import Motion
    from justlmd.pipelines.export.bvh import read_bvh

    e = examples[0]
    rec = _Recorder()
    res = runner.generate(e["audio"], e["lrc"], None, 1.0, 4.0, progress=rec, **FAST)
    frames = 120
    # video: H.264 + AAC, as long as the dance
    streams = _ffprobe_streams(res.video)
    assert streams["video"]["codec_name"] == "h264" and streams["audio"]["codec_name"] == "aac"
    assert abs(float(streams["video"]["duration"]) - frames / 30) < 0.1
    # 3D view: the dance's joints as the page's viewer reads them (centimetre precision) ...
    from justlmd.demo.viewer3d import parse_payload

    fps, joints = parse_payload(res.outputs()[1])
    assert fps == 30 and joints.shape == (frames, 24, 3)
    np.testing.assert_allclose(joints, Motion.load(res.npz).joints(), atol=0.0051)
    # ... and an animated glTF binary with one key per frame among the downloads
    gltf = GLTF2().load(str(res.glb))
    assert gltf.animations and res.glb.read_bytes()[:4] == b"glTF"
    times = gltf.accessors[gltf.animations[0].samplers[0].input]
    assert times.count == frames
    # downloads
    assert read_bvh(res.bvh).num_frames == frames
    motion = Motion.load(res.npz)
    assert motion.num_frames == frames and np.isfinite(motion.poses).all()
    assert [Path(p).suffix for p in res.outputs()[2]] == [".bvh", ".npz", ".glb"]
    # timeline plot
    with Image.open(res.plot) as im:
        assert im.format == "PNG" and im.size[0] >= 600
    # per-request folder, status with the stage timings
    assert res.video.parent == res.glb.parent == res.plot.parent
    assert "4.0 s of dance" in res.status and "diffusion" in res.status and "video" in res.status
    assert {"denoising", "video", "exports", "total"} <= res.timings.keys()
    # progress followed the steps, then rendering, and ends at 1
    descs = [d for _, d in rec.calls]
    assert [d for d in descs if "diffusion step" in d] == [
        f"Dancing: diffusion step {i}/3" for i in (1, 2, 3)
    ]
    assert any("Rendering" in d for d in descs) and rec.calls[-1][0] == 1.0
    fracs = [f for f, _ in rec.calls]
    assert fracs == sorted(fracs)


def test_same_seed_same_dance_and_requests_get_their_own_folder(runner, examples):
    from justlmd.lmd_dataset.core.motion import Motion

    e = examples[1]
    kw = {**FAST, "steps": 2}
    a = runner.generate(e["audio"], e["lrc"], None, 0.0, 2.0, **kw)
    b = runner.generate(e["audio"], e["lrc"], None, 0.0, 2.0, **kw)
    c = runner.generate(e["audio"], e["lrc"], None, 0.0, 2.0, **{**kw, "seed": 1, "scheduler": "dpmsolver"})
    assert a.video.parent != b.video.parent
    pa, pb, pc = (Motion.load(r.npz).poses for r in (a, b, c))
    np.testing.assert_array_equal(pa, pb)
    assert not np.allclose(pa, pc)
    assert runner.pipe.scheduler is runner._model_scheduler  # the model's sampler is put back


def test_beat_snap_can_be_turned_off_and_the_download_says_which(runner, examples):
    from justlmd.lmd_dataset.core.motion import Motion, read_npz_metadata

    e = examples[0]
    kw = {**FAST, "steps": 2}
    on = runner.generate(e["audio"], e["lrc"], None, 0.0, 4.0, **kw)  # the default: snapped
    off = runner.generate(e["audio"], e["lrc"], None, 0.0, 4.0, **kw, beat_snap=False)
    assert read_npz_metadata(on.npz)["beat_snap"] is True and "snapped to the beat" in on.status
    assert read_npz_metadata(off.npz)["beat_snap"] is False and "snapped" not in off.status
    p_on, p_off = Motion.load(on.npz).poses, Motion.load(off.npz).poses
    assert p_on.shape == p_off.shape and not np.allclose(p_on, p_off)
    with pytest.raises(gr.Error, match="Snap to the beat"):
        runner.generate(e["audio"], e["lrc"], None, 0.0, 4.0, **kw, beat_snap="yes")


def test_errors_are_messages_for_people(runner, examples, tmp_path):
    e = examples[0]
    with pytest.raises(gr.Error, match="No song"):
        runner.generate(None, e["lrc"], None, 0.0, 5.0, **FAST)
    bad = tmp_path / "holiday.mp3"
    bad.write_bytes(b"this is not an mp3 at all" * 40)
    with pytest.raises(gr.Error, match=r"Could not read the song holiday\.mp3") as err:
        runner.generate(str(bad), None, None, 0.0, 5.0, **FAST)
    assert str(tmp_path) not in err.value.message  # the upload's temporary path is not shown
    assert err.value.message.count("holiday.mp3") == 1 and "?." not in err.value.message
    assert err.value.message.endswith("Use a wav, mp3, ogg or flac file.")
    with pytest.raises(gr.Error, match=r"too long.*at most 60 s.*on CPU"):
        runner.generate(e["audio"], e["lrc"], None, 0.0, 61.0, **FAST)
    with pytest.raises(gr.Error, match=r"Lyrics, line 2: .*'clap along without a stamp'"):
        runner.generate(e["audio"], BAD_LRC, None, 0.0, 5.0, **FAST)
    lrc = tmp_path / "my song.lrc"
    lrc.write_text(BAD_LRC, encoding="utf-8")
    with pytest.raises(gr.Error, match=r"Lyrics file my song\.lrc, line 2"):
        runner.generate(e["audio"], None, str(lrc), 0.0, 5.0, **FAST)
    with pytest.raises(gr.Error, match=r"Start 40 s is at or after the end of the song"):
        runner.generate(e["audio"], None, None, 40.0, 5.0, **FAST)
    late = "[00:10.00] fine\n[00:45.00] after the end\n"
    with pytest.raises(gr.Error, match=r"Lyrics, line 2: start 45\.000 s is at or beyond"):
        runner.generate(e["audio"], late, None, 0.0, 5.0, **FAST)
    with pytest.raises(gr.Error, match="Steps must be between 1 and"):
        runner.generate(e["audio"], None, None, 0.0, 5.0, **{**FAST, "steps": 0})


def test_lyrics_inputs(runner, examples, tmp_path):
    notes: list[str] = []
    # plain lines are spread over the excerpt being danced, not over the whole song
    lines = runner._read_lyrics(
        "wave your hand\n\nclap along\npoint at the stars\n", None, 30.0, 10.0, 6.0, notes
    )
    assert [(ln.text, ln.start, ln.end) for ln in lines] == [
        ("wave your hand", 10.0, 12.0),
        ("clap along", 12.0, 14.0),
        ("point at the stars", 14.0, 16.0),
    ]
    assert "no time stamps" in notes[-1]
    # an uploaded file wins over the text box (and says so); LRC end markers are dropped
    f = tmp_path / "song.lrc"
    f.write_text(examples[0]["lrc"], encoding="utf-8")
    notes.clear()
    lines = runner._read_lyrics("[00:01.00] ignored", str(f), 31.0, 0.0, 20.0, notes)
    assert lines[0].text == "tell them no tonight" and all(ln.text for ln in lines)
    assert "text box was ignored" in notes[0]
    srt = tmp_path / "song.srt"
    srt.write_text("1\n00:00:01,000 --> 00:00:03,000\nhello there\n", encoding="utf-8")
    assert [
        (ln.text, ln.start, ln.end) for ln in runner._read_lyrics(None, str(srt), 31.0, 0.0, 5.0, [])
    ] == [("hello there", 1.0, 3.0)]
    notes.clear()
    assert runner._read_lyrics("  ", None, 31.0, 0.0, 5.0, notes) == [] and "music only" in notes[0]
    # the text box is content, never a path on the server
    secret = tmp_path / "secret.txt"
    secret.write_text("server secret\n", encoding="utf-8")
    lines = runner._read_lyrics(str(secret), None, 31.0, 0.0, 5.0, [])
    assert [ln.text for ln in lines] == [str(secret)]


def test_duration_past_the_end_is_shortened(runner, examples):
    e = examples[0]
    res = runner.generate(e["audio"], None, None, 28.0, 5.0, **{**FAST, "steps": 2})
    seconds = float(_ffprobe_streams(res.video)["video"]["duration"])
    assert 2.5 < seconds < 3.2 and any("song ends" in n for n in res.notes)
    assert "music only" in res.status


def test_timeline_plot_marks_beats_and_lines(tmp_path):
    from PIL import Image

    from justlmd.lmd_dataset.core.lyrics import LyricLine

    sr = 8000
    y = np.zeros(sr * 6, dtype=np.float32)
    y[:: sr // 2] = 1.0
    joints = np.cumsum(np.random.default_rng(0).normal(0, 0.01, (90, 24, 3)), axis=0)
    p = app.timeline_plot(
        tmp_path / "t.png", y, sr, 1.0, 3.0, np.arange(0, 6, 0.5), [LyricLine("hello", 1.5, 2.5)], joints
    )
    with Image.open(p) as im:
        rgb = np.asarray(im.convert("RGB")).astype(int)
    # beat lines (orange) and a lyric bar (violet) are drawn
    orange = (abs(rgb[..., 0] - 249) < 20) & (abs(rgb[..., 1] - 115) < 30) & (rgb[..., 2] < 60)
    violet = (abs(rgb[..., 0] - 124) < 25) & (rgb[..., 1] < 90) & (rgb[..., 2] > 200)
    assert orange.sum() > 100 and violet.sum() > 500


# ------------------------------------------------------------------------------ the served app


class NetworkGuard:
    """Refuses (and records) socket connections to anything but the loopback interface."""

    def __init__(self):
        self.attempts: list[str] = []
        self._orig = {}

    def _check(self, sock, address) -> None:
        if sock.family in (socket.AF_INET, socket.AF_INET6):
            host = address[0]
            if not (host.startswith("127.") or host in ("::1", "localhost")):
                self.attempts.append(f"{host}:{address[1]}")
                raise ConnectionRefusedError(f"test_demo: no network allowed (tried {host}:{address[1]})")

    def __enter__(self) -> NetworkGuard:
        guard = self
        for name in ("connect", "connect_ex"):
            orig = self._orig[name] = getattr(socket.socket, name)

            def wrapped(sock, address, _orig=orig):
                guard._check(sock, address)
                return _orig(sock, address)

            setattr(socket.socket, name, wrapped)
        return self

    def __exit__(self, *exc) -> None:
        for name, orig in self._orig.items():
            setattr(socket.socket, name, orig)


@pytest.fixture(scope="module")
def network_guard():
    with NetworkGuard() as guard:
        yield guard


@pytest.fixture(scope="module")
def served(demo, network_guard):
    port = free_port()
    demo.launch(
        server_name="127.0.0.1", server_port=port, prevent_thread_lock=True, quiet=True, **app.LAUNCH_KWARGS
    )
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        demo.close()


def test_page_and_api_through_gradio_client(served, examples, network_guard):
    import urllib.request

    from gradio_client import Client, handle_file
    from gradio_client.exceptions import AppError

    with pytest.raises(ConnectionRefusedError, match="no network allowed"):  # the guard is active
        socket.create_connection(("192.0.2.1", 80), timeout=1)
    network_guard.attempts.clear()
    html = urllib.request.urlopen(served, timeout=30).read().decode("utf-8")
    assert "JustLMD" in html
    client = Client(served, verbose=False)
    e = examples[0]
    args = dict(FAST, steps=2)
    video, view3d, files, plot, status = client.predict(
        handle_file(e["audio"]), e["lrc"], None, 0.0, 3.0, *args.values(), api_name="/generate"
    )
    vpath = Path(video["video"] if isinstance(video, dict) else video)
    streams = _ffprobe_streams(vpath)
    assert {"video", "audio"} <= streams.keys()
    assert view3d.startswith("30|90|")  # the 3D view's payload: 3 s at 30 fps
    paths = [Path(f["path"] if isinstance(f, dict) else f) for f in files]
    glb = next(p for p in paths if p.suffix == ".glb")
    assert glb.stat().st_size > 1000
    assert sorted(Path(f["path"] if isinstance(f, dict) else f).suffix for f in files) == [
        ".bvh",
        ".glb",
        ".npz",
    ]
    assert Path(plot).read_bytes()[:4] == b"\x89PNG"
    assert "3.0 s of dance" in status and "snapped to the beat" in status
    with pytest.raises(AppError, match="No song"):
        client.predict(None, e["lrc"], None, 0.0, 3.0, *args.values(), api_name="/generate")
    with pytest.raises(AppError, match="line 2"):
        client.predict(handle_file(e["audio"]), BAD_LRC, None, 0.0, 3.0, *args.values(), api_name="/generate")
    with pytest.raises(AppError, match="60"):  # the slider's cap
        client.predict(
            handle_file(e["audio"]), e["lrc"], None, 0.0, 90.0, *args.values(), api_name="/generate"
        )
    assert network_guard.attempts == []  # launch, page, uploads and API stayed on 127.0.0.1


def test_load_eight_concurrent_requests_against_a_queue_of_four(served, examples):
    import psutil
    from gradio_client import Client, handle_file
    from gradio_client.utils import QueueError

    proc = psutil.Process()
    e = examples[1]
    args = (handle_file(e["audio"]), e["lrc"], None, 0.0, 2.0, *dict(FAST, steps=2).values())
    rss_before = proc.memory_info().rss
    peak = [rss_before]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], proc.memory_info().rss)
            time.sleep(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    client = Client(served, verbose=False)
    # All 8 join within a fraction of a second; one generation takes longer than that.
    jobs = [client.submit(*args, api_name="/generate") for _ in range(8)]
    results: list[str] = []
    for job in jobs:
        try:
            out = job.result(timeout=240)
            results.append("ok" if "2.0 s of dance" in out[-1] else f"bad output {out[-1]!r}")
        except QueueError as exc:
            results.append("queue full" if "Queue is full" in str(exc) else f"queue error {exc}")
        except Exception as exc:  # anything else fails the test, with its message
            results.append(f"{type(exc).__name__}: {exc}")
    stop.set()
    sampler.join()
    assert set(results) <= {"ok", "queue full"}, results
    n_ok = results.count("ok")
    # one running + 4 waiting are accepted; the rest are refused cleanly
    assert n_ok >= 5 and results.count("queue full") >= 1, results
    # the server is still up and serves a final request
    final = Client(served, verbose=False).predict(*args, api_name="/generate")
    assert "2.0 s of dance" in final[-1]
    rss_after = proc.memory_info().rss
    grow_mb = (rss_after - rss_before) / 2**20
    print(
        f"\nload: {n_ok} ok / {8 - n_ok} queue-full; RSS before {rss_before / 2**20:.0f} MB, "
        f"peak {peak[0] / 2**20:.0f} MB, after {rss_after / 2**20:.0f} MB"
    )
    assert grow_mb < 400, f"RSS grew by {grow_mb:.0f} MB over 9 requests"


def test_cli_contract_and_clean_errors(tmp_path, capsys):
    import argparse

    from justlmd.cli import main
    from justlmd.demo import cli

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args([])
    assert (args.host, args.port, args.share, args.model) == ("127.0.0.1", 7860, False, None)
    args = p.parse_args(["--host", "0.0.0.0", "--port", "7999", "--share", "--model", "M"])
    assert (args.host, args.port, args.share, args.model) == ("0.0.0.0", 7999, True, "M")
    assert main(["demo", "--model", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("justlmd demo: error: --model") and "model_index.json" in err
    assert main(["demo", "--port", "0", "--model", str(tmp_path)]) == 2
    assert "--port must be within" in capsys.readouterr().err


def test_cli_device_this_machine_lacks(monkeypatch, model_dir, capsys):
    from justlmd.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(app, "launch_demo", lambda **kw: pytest.fail("launched with a missing device"))
    assert main(["demo", "--device", "cuda", "--model", str(model_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("justlmd demo: error: --device cuda: ") and "use cpu" in err
    assert len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------ the demo's state


def test_status_line_streams_stage_progress_and_keeps_the_last_error(runner, examples):
    e = examples[0]
    stream = runner.generate_stream(e["audio"], e["lrc"], None, 0.0, 2.0, *dict(FAST, steps=3).values())
    updates = list(stream)
    statuses = [u[4] for u in updates]
    assert all(len(u) == 5 for u in updates)
    assert all(isinstance(x, type(gr.skip())) for u in updates[:-1] for x in u[:4])  # media untouched
    running = statuses[:-1]
    assert any("diffusion step" in s for s in running), running
    assert any(re.search(r"Rendering the video: frame \d+/60", s) for s in running), running
    assert all(re.search(r"\d+ % · \d+ s", s) for s in running)
    assert "2.0 s of dance" in statuses[-1] and Path(updates[-1][0]).suffix == ".mp4"
    # an error: the status line carries its title and message (it stays), then the toast
    stream = runner.generate_stream(None, e["lrc"], None, 0.0, 2.0, *FAST.values())
    shown = []
    with pytest.raises(gr.Error, match="No song") as err:
        for u in stream:
            shown.append(u[4])
    assert shown[-1].startswith("✕ **No audio:** No song: upload an audio file")
    assert err.value.title == "No audio"
    # limits are stated, nothing is clamped: 100 s is refused with the cap
    shown.clear()
    with pytest.raises(gr.Error):
        for u in runner.generate_stream(e["audio"], None, None, 0.0, 100.0, *FAST.values()):
            shown.append(u[4])
    assert shown[-1].startswith("✕ **Too long:** Duration 100 s is too long") and "at most 60 s" in shown[-1]


def test_page_disables_the_button_while_busy_and_states_limits(demo):
    cfg = demo.config
    comps = {c["id"]: c for c in cfg["components"]}
    by_elem = {c["props"].get("elem_id"): c for c in cfg["components"] if c.get("props")}
    button, status = by_elem["jl-generate"]["id"], by_elem["jl-status"]["id"]
    # duration and steps are plain number boxes (no silent clamping) that state their limits
    for elem, text in (("jl-duration", "1 to 60 s"), ("jl-steps", "1 to 200")):
        c = by_elem[elem]
        assert c["type"] == "number" and c["props"].get("maximum") is None and text in c["props"]["info"]
    deps = {d["id"]: d for d in cfg["dependencies"]}
    (busy,) = [d for d in deps.values() if (button, "click") in [tuple(t) for t in d["targets"]]]
    assert busy["outputs"] == [button, status] and busy["api_visibility"] == "private"
    (gen,) = [d for d in deps.values() if d.get("api_name") == "generate"]
    assert gen["trigger_after"] == busy["id"] and gen["show_progress"] == "hidden"
    assert gen["outputs"][-1] == status  # the status line is where progress shows, not the video box
    idle = [d for d in deps.values() if d.get("trigger_after") == gen["id"]]
    assert [d["outputs"] for d in idle] == [[button], [button]]  # enabled again after success ...
    assert sorted(bool(d.get("trigger_only_on_failure")) for d in idle) == [False, True]  # ... and error
    assert app._busy()[0]["interactive"] is False and app._idle()["interactive"] is True
    assert comps[status]["props"]["value"].startswith("Pick an example")


def test_stereo_song_keeps_its_channels_and_lyrics_outside_are_noted(runner, examples, tmp_path):
    import soundfile as sf

    from justlmd.lmd_dataset.core.motion import read_npz_metadata
    from justlmd.lmd_dataset.core.music import load_audio

    y, sr = load_audio(examples[0]["audio"])
    stereo = tmp_path / "stereo.flac"
    sf.write(stereo, np.stack([y, 0.5 * y[::-1]], axis=1), sr)
    late = "[00:20.00] wave your hand now\n[00:24.00] clap along\n"
    res = runner.generate(str(stereo), late, None, 1.0, 2.0, **{**FAST, "steps": 2})
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "a:0", "-show_entries", "stream=channels", "-of", "json",
         str(res.video)], check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    assert json.loads(out)["streams"][0]["channels"] == 2
    assert any(
        "none of the 2 lyric lines is sung in the excerpt 1.00-3.00 s (the lyrics are sung from 20.00 to" in n
        for n in res.notes
    ), res.notes
    assert "none of the 2 lyric lines" in res.status
    meta = read_npz_metadata(res.npz)  # the download records where it is in the song
    assert (meta["audio_start"], meta["duration"], meta["fps"]) == (1.0, 2.0, 30.0) and meta["lyrics"] == []
    empty = tmp_path / "empty.lrc"
    empty.write_text("", encoding="utf-8")
    notes: list[str] = []
    assert runner._read_lyrics(None, str(empty), 30.0, 0.0, 5.0, notes) == []
    assert notes == ["the lyrics file empty.lrc has no lyric lines: the dance follows the music only"]


def test_api_streams_progress_into_the_status(served, examples):
    from gradio_client import Client, handle_file

    e = examples[1]
    client = Client(served, verbose=False)
    job = client.submit(handle_file(e["audio"]), e["lrc"], None, 0.0, 2.0, *dict(FAST, steps=3).values(),
                        api_name="/generate")  # fmt: skip
    final = job.result(timeout=240)
    statuses = [o[-1] for o in job.outputs() if o and isinstance(o[-1], str)]
    assert "2.0 s of dance" in final[-1]
    assert any("diffusion step" in s for s in statuses) and any(
        "Rendering the video: frame" in s for s in statuses
    )
