"""Training (accelerate), checkpoint/resume, two-process CPU runs, export, and evaluation."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

from justlmd.pipelines.training import Trainer, load_config

TINY_MODEL = {
    "d_model": 32,
    "num_layers": 2,
    "num_heads": 2,
    "ff_dim": 64,
    "num_cond_layers": 1,
    "patch_size": 3,
}


def _cfg(out: Path, data: Path, cache: Path, **over):
    overrides = [
        f"output_dir={out}",
        f"data.data_dir={data}",
        f"data.cache_dir={cache}",
        "data.stride_frames=30",
        "data.validation_fraction=0.0",
        "batch_size=4",
        "max_steps=6",
        "warmup_steps=2",
        "log_every=1",
        "val_every=0",
        "val_batches=1",
        "checkpoint_every=3",
        "sample_windows=2",
        "sample_steps=2",
        "time_limit_minutes=null",
        f"model.overrides={json.dumps(TINY_MODEL)}",
    ] + [f"{k}={v}" for k, v in over.items()]
    return load_config(None, overrides)


def _losses(out: Path) -> list[float]:
    import csv

    with open(out / "log.csv") as fh:
        return [float(r["train_total"]) for r in csv.DictReader(fh)]


def test_config_overrides_and_errors(tmp_path):
    cfg = load_config(
        "configs/lmd_synth_tiny.yaml", ["max_steps=7", "data.stride_frames=30", "model.preset=tiny"]
    )
    assert cfg.max_steps == 7 and cfg.data.stride_frames == 30 and cfg.model.preset == "tiny"
    with pytest.raises(ValueError, match="unknown config key"):
        load_config(None, ["no_such_key=1"])
    with pytest.raises(ValueError, match="key=value"):
        load_config(None, ["max_steps"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_stepz: 3\n")
    with pytest.raises(ValueError, match="max_stepz"):
        load_config(bad)
    assert load_config("lmd_synth3_tiny_minsnr").timestep_weighting == "min_snr"


def test_configs_ship_with_the_package_and_resolve_by_name(tmp_path, monkeypatch):
    from justlmd.pipelines.training import CONFIGS_DIR, bundled_configs, resolve_config

    assert {"lmd_synth_tiny", "lmd_synth2_tiny", "distill_guidance_tiny"} <= set(bundled_configs())
    want = CONFIGS_DIR / "lmd_synth2_tiny.yaml"
    monkeypatch.chdir(tmp_path)  # not the repository: names resolve without a configs/ folder here
    for spelling in ("lmd_synth2_tiny", "lmd_synth2_tiny.yaml", "configs/lmd_synth2_tiny.yaml"):
        assert resolve_config(spelling) == want, spelling
    own = tmp_path / "lmd_synth2_tiny"  # a file of the user's wins over the packaged name
    own.write_text("max_steps: 3\n")
    assert (
        resolve_config("lmd_synth2_tiny").resolve() == own and load_config("lmd_synth2_tiny").max_steps == 3
    )
    with pytest.raises(
        FileNotFoundError,
        match=r"config file not found: no_such \(neither a file nor a packaged config; packaged: .*lmd_synth2_tiny",
    ):
        load_config("no_such")


def test_resume_reaches_the_same_loss_as_an_uninterrupted_run(tmp_path, synth_dir):
    cache = tmp_path / "cache"
    full = Trainer(_cfg(tmp_path / "full", synth_dir, cache), show_progress=False)
    full.setup()
    full.train()
    # Stop after 3 steps (the checkpoint), then resume to 6 in a fresh trainer.
    part = Trainer(_cfg(tmp_path / "part", synth_dir, cache, max_steps=6), show_progress=False)
    part.setup()
    part.cfg.max_steps = 3
    part.train()
    assert (tmp_path / "part" / "checkpoints" / "step-0000003").is_dir()
    resumed = Trainer(_cfg(tmp_path / "part", synth_dir, cache, resume="latest"), show_progress=False)
    resumed.setup()
    assert resumed.step == 3
    resumed.train()
    a, b = _losses(tmp_path / "full"), _losses(tmp_path / "part")
    assert len(a) == 6 and len(b) == 6
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
    # EMA weights agree too.
    import torch

    ema_a = [p.detach().clone() for p in full.ema_model().parameters()]
    ema_b = [p.detach().clone() for p in resumed.ema_model().parameters()]
    assert all(torch.allclose(x, y, atol=1e-6) for x, y in zip(ema_a, ema_b))


def test_training_exports_a_loadable_pipeline_with_a_model_card(tmp_path, synth_dir):
    import torch

    from justlmd.pipelines import LMDPipeline

    trainer = Trainer(_cfg(tmp_path / "run", synth_dir, tmp_path / "cache"), show_progress=False)
    trainer.setup()
    summary = trainer.train()
    assert summary["steps"] == 6
    losses = _losses(tmp_path / "run")
    assert all(np.isfinite(losses))
    metrics = trainer.sample_metrics()
    assert metrics["sample_gesture_accuracy"] is None or 0.0 <= metrics["sample_gesture_accuracy"] <= 1.0
    path = trainer.export(summary={**summary, "command": "justlmd train (test)"})
    card = (path / "README.md").read_text()
    assert "SYNTHETIC" in card and "Seed 0" in card and "steps 6" in card
    assert list((tmp_path / "run" / "tensorboard").glob("events.*"))
    pipe = LMDPipeline.from_pretrained(str(path))
    pipe.denoiser.eval()
    song = next((synth_dir / "Songs_Synth").iterdir())
    out = pipe(
        str(song / "audio.wav"),
        str(song / "lyrics.lrc"),
        duration=3.0,
        num_inference_steps=2,
        generator=torch.Generator().manual_seed(0),
    )
    assert out.poses.shape == (1, 90, 72) and np.isfinite(out.poses).all()


def test_init_from_starts_from_a_trained_pipeline_and_keeps_its_music_normaliser(tmp_path, synth_dir):
    import torch

    from justlmd.lmd_dataset.normalizer import MotionNormalizer

    first = Trainer(_cfg(tmp_path / "a", synth_dir, tmp_path / "cache"), show_progress=False)
    first.setup()
    path = first.export(summary={**first.train(), "command": "justlmd train (test)"})
    source = first.accelerator.unwrap_model(first.model)
    music = MotionNormalizer.from_pretrained(str(path / "music_normalizer"))
    music.data_max.mul_(2.0)  # so that keeping it (rather than refitting) is visible
    music.save_pretrained(str(path / "music_normalizer"))
    tuned = Trainer(
        _cfg(tmp_path / "b", synth_dir, tmp_path / "cache", **{"model.init_from": str(path)}),
        show_progress=False,
    )
    tuned.setup()
    start = tuned.accelerator.unwrap_model(tuned.model).state_dict()
    exported = type(source).from_pretrained(str(path / "denoiser")).state_dict()
    for k, v in exported.items():
        torch.testing.assert_close(start[k], v)
    torch.testing.assert_close(tuned.music_normalizer.data_max, music.data_max)
    bad = Trainer(
        _cfg(tmp_path / "c", synth_dir, tmp_path / "cache", **{"model.init_from": str(path), "model.overrides":
             json.dumps({**TINY_MODEL, "d_model": 64})}), show_progress=False,
    )  # fmt: skip
    with pytest.raises(ValueError, match="does not match the model config"):
        bad.setup()
    with pytest.raises(FileNotFoundError, match="not a pipeline folder"):
        Trainer(_cfg(tmp_path / "d", synth_dir, tmp_path / "cache", **{"model.init_from": str(tmp_path)}),
                show_progress=False).setup()  # fmt: skip
    # Depth growth: 3 layers from the 2-layer run, the middle one new; without init_layers the
    # extra layer is an architecture mismatch.
    deeper = json.dumps({**TINY_MODEL, "num_layers": 3})
    grown = Trainer(
        _cfg(tmp_path / "e", synth_dir, tmp_path / "cache", **{"model.init_from": str(path),
             "model.overrides": deeper, "model.init_layers": "[0, -1, 1]"}), show_progress=False,
    )  # fmt: skip
    grown.setup()
    layers = grown.accelerator.unwrap_model(grown.model).layers
    torch.testing.assert_close(layers[2].cross_attn.to_q.weight, exported["layers.1.cross_attn.to_q.weight"])
    assert layers[1].ff.net[3].weight.abs().sum() == 0
    with pytest.raises(ValueError, match="num_layers"):
        Trainer(_cfg(tmp_path / "f", synth_dir, tmp_path / "cache", **{"model.init_from": str(path),
                "model.overrides": deeper}), show_progress=False).setup()  # fmt: skip


def test_grown_model_starts_exactly_where_its_source_ended():
    """Depth growth (``model.init_layers``): new identity layers between copied ones give the
    source's output bit for bit at the start, and they still learn (their gradients are not 0)."""
    import torch

    from justlmd.models import LMDDenoiser
    from justlmd.pipelines.training import grown_state_dict

    kw = {**TINY_MODEL, "lyrics_dim": 16, "dropout": 0.0}
    torch.manual_seed(0)
    src = LMDDenoiser(**kw)
    with torch.no_grad():  # trained-looking weights: FiLM and output layers are zero at init
        for name, p in src.named_parameters():
            if "film" in name or "output_proj" in name:
                p.copy_(torch.randn_like(p) * 0.1)
    src.eval()
    dst = LMDDenoiser(**{**kw, "num_layers": 4}).eval()
    dst.load_state_dict(grown_state_dict(src, dst, [0, -1, 1, -1]))
    g = torch.Generator().manual_seed(1)
    x, music = torch.randn(2, 40, 151, generator=g), torch.randn(2, 40, 35, generator=g)
    lyrics, active = torch.randn(2, 40, 16, generator=g), torch.rand(2, 40, generator=g) > 0.5
    ts = torch.tensor([10, 900])
    with torch.no_grad():
        want = src(x, ts, music, lyrics, active).sample
    got = dst(x, ts, music, lyrics, active).sample
    torch.testing.assert_close(got, want, rtol=0, atol=1e-6)
    torch.testing.assert_close(dst.layers[2].ff.net[0].weight, src.layers[1].ff.net[0].weight)
    got.square().mean().backward()
    assert dst.layers[1].self_attn.to_out.weight.grad.abs().sum() > 0
    assert dst.layers[3].ff.net[3].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="one per layer"):
        grown_state_dict(src, dst, [0, 1])
    with pytest.raises(ValueError, match="-1 or a layer index 0..1"):
        grown_state_dict(src, dst, [0, 1, 2, -1])


def test_evaluate_cli_writes_the_documented_keys(tmp_path, synth_dir):
    from justlmd.cli import main

    trainer = Trainer(_cfg(tmp_path / "run", synth_dir, tmp_path / "cache", max_steps=2), show_progress=False)
    trainer.setup()
    trainer.train()
    model = trainer.export()
    out = tmp_path / "eval.json"
    rc = main(
        [
            "evaluate",
            "--model",
            str(model),
            "--data",
            str(synth_dir),
            "--split",
            "test",
            "--steps",
            "2",
            "--max-seconds",
            "10",
            "--guidance-start",
            "0.5",
            "--json",
            str(out),
        ]
    )
    assert rc == 0
    result = json.loads(out.read_text())
    # The sampler flags are generate's: what ran is recorded, the rest the model's own.
    assert result["settings"]["guidance_start"] == 0.5 and result["settings"]["guidance_scale"] == 2.0
    assert result["settings"]["lyrics_guidance_start"] == 0.5
    for key in ("fid_k", "fid_g", "div_k", "div_g", "bas", "pfc", "gesture_accuracy"):
        assert key in result
    assert set(result["rows"]) == {"model", "model (music only)", "ground truth", "random"}
    gt = result["rows"]["ground truth"]
    # The ground truth against itself: FID ~ 0; LMD-Synth's own dance performs its gestures.
    assert gt["fid_k"] is None or gt["fid_k"] < 1e-6
    assert gt["gesture_accuracy"] is None or gt["gesture_accuracy"] >= 0.95


def test_evaluate_cli_names_the_flags_when_a_models_own_start_empties_the_interval(
    tmp_path, synth_dir, capsys
):
    from justlmd.cli import main
    from justlmd.pipelines import LMDPipeline

    trainer = Trainer(_cfg(tmp_path / "run", synth_dir, tmp_path / "cache", max_steps=1), show_progress=False)
    trainer.setup()
    trainer.train()
    own = tmp_path / "own"
    LMDPipeline.from_pretrained(
        str(trainer.export()), sampler_defaults={"guidance_start": 0.2}
    ).save_pretrained(own)
    out = tmp_path / "eval.json"
    argv = [
        "evaluate",
        "--model",
        str(own),
        "--data",
        str(synth_dir),
        "--guidance-end",
        "0.1",
        "--json",
        str(out),
    ]
    capsys.readouterr()
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and "got 0.2 and 0.1 (the --guidance-start/--guidance-end flags with" in err, err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.slow
def test_two_process_cpu_training_with_torchrun(tmp_path, synth_dir):
    out = tmp_path / "ddp"
    overrides = [
        f"output_dir={out}", f"data.data_dir={synth_dir}", f"data.cache_dir={tmp_path / 'cache'}",
        "data.stride_frames=30", "data.validation_fraction=0.0", "batch_size=4", "max_steps=3",
        "warmup_steps=1", "log_every=1", "val_every=0", "checkpoint_every=0", "sample_windows=2",
        "sample_steps=2", "time_limit_minutes=null", f"model.overrides={json.dumps(TINY_MODEL)}",
    ]  # fmt: skip
    env = {**os.environ, "ACCELERATE_USE_CPU": "true", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(free_port()), "-m", "justlmd.pipelines.train_cli", "--config", "lmd_synth_tiny",
           "--no-progress", *overrides]  # fmt: skip
    proc = subprocess.run(
        cmd, env=env, capture_output=True, text=True, timeout=600, cwd=Path(__file__).parents[1]
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 3
    assert (out / "pipeline" / "model_index.json").is_file()
    assert len(_losses(out)) == 3


def test_trains_a_few_steps_on_the_real_motion_sample(tmp_path, sample_motion_songs):
    """Real JustLMD motion and lyrics with a STAND-IN audio track (the real audio is not
    redistributable): a generated click track long enough for the motion."""
    import soundfile

    from justlmd.lmd_dataset.core.lyrics import read_lyrics

    raw = tmp_path / "raw" / "Songs_2020"
    for song in sample_motion_songs[:1]:
        dst = raw / song.name
        dst.mkdir(parents=True)
        for name in ("lyrics.lrc", "sliced.json"):
            shutil.copy(song / name, dst / name)
        data = json.loads((song / "smplfull.json").read_text())
        keep = sorted(data)[:600]  # 20 s keeps the test quick
        (dst / "smplfull.json").write_text(json.dumps({k: data[k] for k in keep}))
        lines = read_lyrics(dst / "lyrics.lrc")
        sr = 18000
        n = int((max(lines[0].start + 21.0, lines[-1].start + 5.0)) * sr)
        click = np.zeros(n, np.float32)
        click[:: sr // 2] = 0.8  # stand-in audio: a 120 BPM click
        soundfile.write(dst / "audio.wav", np.stack([click, click], 1), sr)
    cfg = _cfg(tmp_path / "run", tmp_path / "raw", tmp_path / "cache", max_steps=3)
    trainer = Trainer(cfg, show_progress=False)
    trainer.setup()
    assert not trainer.train_set.synthetic
    trainer.train()
    assert all(np.isfinite(_losses(tmp_path / "run")))


def test_model_card_credits_real_dancers_named_by_the_data_manifest(tmp_path):
    from justlmd.pipelines.training import TrainConfig, model_card

    class Windows:  # what model_card reads of a WindowSet
        synthetic = True
        song_ids = ["a", "b"]

        def __len__(self) -> int:
            return 10

    data = tmp_path / "lmd-synth3"
    data.mkdir()
    (data / "manifest.json").write_text(
        json.dumps(
            {"generator": "lmd-synth-3", "dancers": {"kind": "aistpp", "credit": "AIST++ (CC BY 4.0)"}}
        )
    )
    cfg = TrainConfig()
    cfg.data.data_dir = str(data)
    cfg.model.init_from = "runs/previous/lmd-synth-tiny"
    card = model_card(cfg, {}, None, Windows())
    assert "datasets: [lmd-synth-3, aist++]" in card and "base_model: runs/previous/lmd-synth-tiny" in card
    assert "real AIST++ dancers" in card and "AIST++ (CC BY 4.0)" in card
    assert "procedurally generated dance" not in card
    (data / "manifest.json").write_text(json.dumps({"generator": "lmd-synth-2"}))  # a procedural dancer
    card = model_card(cfg, {}, None, Windows())
    assert "procedurally generated dance" in card and "aist++" not in card


def test_keyword_frame_weight_puts_more_loss_on_the_frames_of_gesture_lines(tmp_path, synth_dir):
    import torch

    from justlmd.lmd_dataset.core.keywords import keyword_of
    from justlmd.pipelines.training import keyword_frame_weights

    trainer = Trainer(
        _cfg(tmp_path / "run", synth_dir, tmp_path / "cache", keyword_frame_weight=4.0), show_progress=False
    )
    trainer.setup()
    ws = trainer.train_set
    texts = sorted(trainer.texts, key=trainer.texts.get)
    want = np.array([[i >= 0 and keyword_of(texts[i]) is not None for i in row] for row in ws.text_ids])
    assert want.any() and not want.all()  # the synthetic songs have keyword and other lines
    idx = np.flatnonzero(want.any(axis=1) & ~want.all(axis=1))[:4]  # windows with both kinds of frames
    assert len(idx) == 4
    batch = trainer._tensors(ws, idx)
    np.testing.assert_array_equal(batch["keyword"].numpy(), want[idx])

    w = keyword_frame_weights(batch["keyword"], torch.tensor([False, True, False, False]), 4.0)
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    kw = batch["keyword"][0]
    assert torch.allclose(w[1], w[1, :1].expand_as(w[1]))  # lyrics dropped: no extra weight
    torch.testing.assert_close(w[0][kw], torch.full_like(w[0][kw], 4.0) * w[0][~kw][0])
    torch.testing.assert_close(w[0][~kw], w[1][~kw])

    def loss(weight: float) -> float:
        trainer.cfg.keyword_frame_weight = weight
        return float(trainer._loss(batch, torch.Generator().manual_seed(3), train=True)["total"])

    assert loss(4.0) != loss(1.0)
    # Validation losses stay unweighted.
    trainer.cfg.keyword_frame_weight = 4.0
    a = float(trainer._loss(batch, torch.Generator().manual_seed(3), train=False)["total"])
    trainer.cfg.keyword_frame_weight = 1.0
    b = float(trainer._loss(batch, torch.Generator().manual_seed(3), train=False)["total"])
    assert a == b
    with pytest.raises(ValueError, match="keyword_frame_weight"):
        Trainer(
            _cfg(tmp_path / "run2", synth_dir, tmp_path / "cache", keyword_frame_weight=0),
            show_progress=False,
        ).setup()
