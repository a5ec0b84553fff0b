"""``justlmd train`` in distill mode: few-step students with folded guidance, resume, export,
and the pipeline's handling of a distilled model."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

# One tiny-run recipe for training and distillation tests (and the session's synth_dir).
from test_training import _cfg as _train_cfg  # noqa: E402
from test_training import _losses  # noqa: E402

from justlmd.pipelines.training import Trainer


def _cfg(out: Path, data: Path, cache: Path, **over):
    return _train_cfg(out, data, cache, **{"max_steps": 4, "warmup_steps": 1, "checkpoint_every": 2, **over})


@pytest.fixture(scope="module")
def teacher(tmp_path_factory, synth_dir) -> Path:
    """A tiny diffusion model trained for a few steps and exported: the teacher."""
    root = tmp_path_factory.mktemp("teacher")
    trainer = Trainer(_cfg(root / "run", synth_dir, root / "cache", max_steps=3), show_progress=False)
    trainer.setup()
    summary = trainer.train()
    return trainer.export(summary=summary)


def _distill(out: Path, synth_dir: Path, teacher: Path, method: str = "consistency", **over):
    from justlmd.pipelines.distillation import DistillTrainer

    cfg = _cfg(
        out,
        synth_dir,
        out.parent / "cache",
        mode="distill",
        **{"distill.teacher": teacher, "distill.method": method},
        **over,
    )
    return DistillTrainer(cfg, show_progress=False)


def test_teacher_guided_x0_is_the_pipeline_guidance_formula(teacher):
    from justlmd.pipelines import LMDPipeline
    from justlmd.pipelines.distillation import teacher_guided_x0

    den = LMDPipeline.from_pretrained(str(teacher)).denoiser.eval()
    g = torch.Generator().manual_seed(0)
    b, t_len = 3, 30
    batch = {
        "music": torch.randn(b, t_len, den.config.music_dim, generator=g),
        "lyrics": torch.randn(b, t_len, den.config.lyrics_dim, generator=g),
        "active": torch.ones(b, t_len, dtype=torch.bool),
    }
    x_t, t = torch.randn(b, t_len, 151, generator=g), torch.tensor([10, 500, 990])
    no = torch.zeros(b, dtype=torch.bool)

    def row(dm, dl):
        return den(x_t, t, music=batch["music"], lyrics=batch["lyrics"], lyrics_active=batch["active"],
                   drop_music=torch.full((b,), dm), drop_lyrics=torch.full((b,), dl)).sample.float()  # fmt: skip

    with torch.no_grad():
        full, music, uncond = row(False, False), row(False, True), row(True, True)
        got = teacher_guided_x0(den, x_t, t, batch, no, no, 2.0, 1.0)
        torch.testing.assert_close(got, uncond + 2.0 * (full - uncond) + (full - music), atol=1e-5, rtol=1e-5)
        # Lyrics dropped for a sample: its full row is the music-only row, so g_l has no effect.
        yes = torch.ones(b, dtype=torch.bool)
        a = teacher_guided_x0(den, x_t, t, batch, no, yes, 2.0, 1.0)
        torch.testing.assert_close(a, teacher_guided_x0(den, x_t, t, batch, no, yes, 2.0, 0.0))
        # Per-sample weights: each sample as if guided with its own pair.
        g_s, gl_s = torch.tensor([1.0, 3.0, 2.0]), torch.tensor([0.0, 0.0, 1.0])
        per = teacher_guided_x0(den, x_t, t, batch, no, no, g_s, gl_s)
        for i in range(b):
            one = teacher_guided_x0(den, x_t, t, batch, no, no, float(g_s[i]), float(gl_s[i]))
            torch.testing.assert_close(per[i], one[i], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(per[0], full[0], atol=1e-5, rtol=1e-5)  # g 1, g_l 0: the full row


@pytest.mark.parametrize("start,end", [(0.2, 1.0), (0.0, 0.5), (0.33, 0.9), (0.0, 1.0)])
def test_guidance_at_guides_the_noise_levels_of_the_steps_the_pipeline_guides(start, end):
    from justlmd.models.diffusion import make_scheduler
    from justlmd.pipelines.distillation import guidance_at
    from justlmd.pipelines.pipeline_lmd import _guided_steps

    n = 50
    sched = make_scheduler("ddim")
    sched.set_timesteps(n)
    steps = _guided_steps(start, end, n) or range(n)
    g, g_l = guidance_at(sched.timesteps, 1000, n, ((start, end), (0.0, 1.0)), 3.0, 0.5)
    assert g.tolist() == [3.0 if i in steps else 1.0 for i in range(n)]
    assert g_l.tolist() == [0.5] * n
    # The lyrics interval on its own; a training time between two grid times goes to the nearer.
    g, g_l = guidance_at(sched.timesteps, 1000, n, ((0.0, 1.0), (start, end)), 3.0, 0.5)
    assert g.tolist() == [3.0] * n and g_l.tolist() == [0.5 if i in steps else 0.0 for i in range(n)]
    g, _ = guidance_at(torch.tensor([999, 812, 808, 806, 0]), 1000, n, ((0.2, 1.0), (0.0, 1.0)), 3.0, 0.0)
    assert g.tolist() == [1.0, 1.0, 3.0, 3.0, 3.0]  # 819 is step 9 (unguided), 799 step 10


def test_consistency_student_exports_an_lcm_pipeline_with_folded_guidance(tmp_path, synth_dir, teacher):
    from diffusers import LCMScheduler

    from justlmd.pipelines import LMDPipeline
    from justlmd.pipelines._inputs import LMDWarning

    trainer = _distill(tmp_path / "run", synth_dir, teacher)
    trainer.setup()
    # The student starts as the teacher, with the teacher's normalisers and music recipe.
    for p_s, p_t in zip(trainer.model.parameters(), trainer.teacher.parameters()):
        assert torch.equal(p_s, p_t)
    summary = trainer.train()
    assert summary["steps"] == 4 and all(np.isfinite(_losses(tmp_path / "run")))
    assert not all(
        torch.equal(a, b) for a, b in zip(trainer.model.parameters(), trainer.teacher.parameters())
    )
    path = trainer.export(summary=summary)

    pipe = LMDPipeline.from_pretrained(str(path))
    pipe.denoiser.eval()
    assert isinstance(pipe.scheduler, LCMScheduler)
    assert pipe.distillation["method"] == "consistency" and pipe.distillation["num_inference_steps"] == 4
    assert pipe.distillation["guidance_scale"] == 2.0 and pipe.distillation["lyrics_guidance_scale"] == 1.0
    teacher_pipe = LMDPipeline.from_pretrained(str(teacher))
    torch.testing.assert_close(pipe.normalizer.data_min, teacher_pipe.normalizer.data_min)

    rows: list[int] = []
    pipe.denoiser.register_forward_pre_hook(
        lambda m, args, kw: rows.append(int(args[0].shape[0])), with_kwargs=True
    )
    song = next((synth_dir / "Songs_Synth").iterdir())
    audio, lrc = str(song / "audio.wav"), str(song / "lyrics.lrc")
    out = pipe(audio, lrc, start=4.0, duration=3.0, generator=torch.Generator().manual_seed(0))
    assert out.poses.shape == (1, 90, 72) and np.isfinite(out.poses).all()
    # Its own step count by default, one row per window and step (no guidance rows).
    assert rows == [1, 1, 1, 1]
    # Other guidance settings warn and are ignored: the same dance.
    for kw, message in (
        ({"guidance_scale": 3.0}, "guidance_scale=3.0 is ignored"),
        ({"guidance_start": 0.3}, "guidance_start=0.3 / guidance_end=1 are ignored"),
    ):
        with pytest.warns(LMDWarning, match=message):
            again = pipe(
                audio, lrc, start=4.0, duration=3.0, generator=torch.Generator().manual_seed(0), **kw
            )
        np.testing.assert_array_equal(again.poses, out.poses)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LMDWarning)  # the folded values themselves do not warn
        pipe(
            audio,
            lrc,
            start=4.0,
            duration=3.0,
            guidance_scale=2.0,
            lyrics_guidance_scale=1.0,
            num_inference_steps=1,
        )
    # The teacher keeps its defaults: 50 steps, three guidance rows.
    rows.clear()
    teacher_pipe.denoiser.register_forward_pre_hook(
        lambda m, args, kw: rows.append(int(args[0].shape[0])), with_kwargs=True
    )
    teacher_pipe(audio, lrc, start=4.0, duration=3.0, num_inference_steps=2)
    assert rows == [3, 3]


def test_distillation_resumes_exactly(tmp_path, synth_dir, teacher):
    full = _distill(tmp_path / "full", synth_dir, teacher)
    full.setup()
    full.train()
    part = _distill(tmp_path / "part", synth_dir, teacher)
    part.setup()
    part.cfg.max_steps = 2
    part.train()
    resumed = _distill(tmp_path / "part", synth_dir, teacher, resume="latest")
    resumed.setup()
    assert resumed.step == 2
    resumed.train()
    np.testing.assert_allclose(_losses(tmp_path / "part"), _losses(tmp_path / "full"), rtol=1e-5, atol=1e-8)
    # The consistency target network is part of the saved state.
    for a, b in zip(full.target.parameters(), resumed.target.parameters()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)


def test_guidance_distillation_samples_with_ddim(tmp_path, synth_dir, teacher):
    from diffusers import DDIMScheduler

    from justlmd.pipelines import LMDPipeline

    trainer = _distill(tmp_path / "run", synth_dir, teacher, method="guidance", max_steps=2)
    trainer.setup()
    path = trainer.export(summary=trainer.train())
    pipe = LMDPipeline.from_pretrained(str(path))
    assert isinstance(pipe.scheduler, DDIMScheduler) and pipe.distillation["method"] == "guidance"
    assert "distilled" in (path / "README.md").read_text().lower()


def test_bad_distillation_settings_are_named(tmp_path, synth_dir, teacher):
    with pytest.raises(ValueError, match="distill.method"):
        _distill(tmp_path / "a", synth_dir, teacher, method="progressive").setup()
    student = _distill(tmp_path / "b", synth_dir, teacher, max_steps=1)
    student.setup()
    path = student.export(summary=student.train())
    with pytest.raises(ValueError, match="itself a distilled student"):
        _distill(tmp_path / "c", synth_dir, path).setup()
    with pytest.raises(ValueError, match="mode must be"):
        from justlmd.pipelines.train_cli import run

        class Args:
            config = None
            overrides = ["mode=distil"]
            no_progress = True
            no_export = True

        run(Args())


@pytest.fixture(scope="module")
def student_dir(tmp_path_factory, synth_dir, teacher) -> Path:
    root = tmp_path_factory.mktemp("student")
    trainer = _distill(root / "run", synth_dir, teacher, max_steps=1)
    trainer.setup()
    return trainer.export(summary=trainer.train())


def test_demo_offers_the_student_as_its_default_sampler(tmp_path, synth_dir, teacher, student_dir):
    gr = pytest.importorskip("gradio")
    from justlmd.demo import app
    from justlmd.lmd_dataset.core.motion import read_npz_metadata
    from justlmd.pipelines import LMDPipeline

    demo = app.build_demo(teacher, fast_model=student_dir, output_root=tmp_path / "out", video_size=(96, 72))
    runner = demo.runner
    assert runner.fast_pipe is not None and runner.fast_pipe.distillation["method"] == "consistency"
    sampler = next(c for c in demo.config["components"] if c.get("props", {}).get("elem_id") == "jl-sampler")
    assert sampler["props"]["value"] == app.FAST_SAMPLER
    song = next((synth_dir / "Songs_Synth").iterdir())
    res = runner.generate(
        str(song / "audio.wav"), None, None, start=4.0, duration=2.0, steps=50, scheduler=app.FAST_SAMPLER,
        body="stick figure",
    )  # fmt: skip
    meta = read_npz_metadata(res.npz)
    # The student's own 4 steps and folded guidance, whatever the Steps field says.
    assert meta["steps"] == 4 and meta["guidance"] == 2.0 and meta["lyrics_guidance"] == 1.0
    assert Path(meta["model"]).resolve() == student_dir.resolve()  # the student, not the teacher
    # Without a student the choice is refused with a message; a non-distilled "student" is an error.
    plain = app.DanceDemo(LMDPipeline.from_pretrained(str(teacher)), output_root=tmp_path / "o2")
    with pytest.raises(gr.Error, match="no distilled student"):
        plain.generate(str(song / "audio.wav"), duration=2.0, scheduler=app.FAST_SAMPLER)
    with pytest.raises(ValueError, match="distilled student"):
        app.DanceDemo(plain.pipe, fast_pipe=plain.pipe)


def test_the_bundled_fast_student_runs_one_row_per_window_and_step():
    from diffusers import DDIMScheduler

    from justlmd.pipelines.bundled import DEFAULT_MODEL, fast_model_path
    from justlmd.pipelines.pipeline_lmd import load_pipeline

    path = fast_model_path()
    assert path is not None, "pipelines/pretrained/lmd-synth-tiny-fast is part of the package"
    pipe = load_pipeline(path)
    teacher = load_pipeline(DEFAULT_MODEL)
    d = pipe.distillation
    assert d["method"] == "guidance" and d["num_inference_steps"] == 4
    assert isinstance(pipe.scheduler, DDIMScheduler)
    # The teacher's inputs exactly: same music recipe and normalisers.
    assert pipe.music_recipe == teacher.music_recipe
    torch.testing.assert_close(pipe.normalizer.data_max, teacher.normalizer.data_max)
    card = (path / "README.md").read_text()
    assert "SYNTHETIC" in card and "distilled" in card.lower()
    rows: list[int] = []
    pipe.denoiser.register_forward_pre_hook(
        lambda m, args, kw: rows.append(int(args[0].shape[0])), with_kwargs=True
    )
    sr = 22050
    t = np.arange(3 * sr) / sr
    clicks = (np.sin(2 * np.pi * 440 * t) * (np.mod(t, 0.5) < 0.05)).astype(np.float32)
    out = pipe(
        clicks, [("wave your hand", 0.5, 2.5)], sampling_rate=sr, generator=torch.Generator().manual_seed(0)
    )
    assert out.poses.shape == (1, 90, 72) and np.isfinite(out.poses).all()
    assert rows == [1, 1, 1, 1]


def test_student_init_starts_from_an_earlier_student(tmp_path, synth_dir, teacher):
    from justlmd.models.denoiser import LMDDenoiser

    earlier = _distill(
        tmp_path / "earlier", synth_dir, teacher, method="guidance", max_steps=4, ema_decay=0.0
    )
    earlier.setup()
    student_dir = earlier.export(summary=earlier.train())
    trainer = _distill(
        tmp_path / "run", synth_dir, teacher, method="guidance", max_steps=1,
        **{"distill.student_init": student_dir},
    )  # fmt: skip
    trainer.setup()
    init = LMDDenoiser.from_pretrained(str(student_dir / "denoiser")).state_dict()
    got = trainer.accelerator.unwrap_model(trainer.model).state_dict()
    teacher_w = LMDDenoiser.from_pretrained(str(teacher / "denoiser")).state_dict()
    assert any(not torch.equal(init[k], teacher_w[k]) for k in init)  # the two starts differ
    for k in init:
        torch.testing.assert_close(got[k], init[k])
    assert trainer.accelerator.unwrap_model(trainer.model).config.distillation["method"] == "guidance"
    path = trainer.export(summary=trainer.train())
    assert "Started from the student" in (path / "README.md").read_text()
    with pytest.raises(FileNotFoundError, match="student_init"):
        _distill(tmp_path / "b", synth_dir, teacher, **{"distill.student_init": tmp_path}).setup()


def _teacher_with_defaults(tmp_path: Path, teacher: Path, **sampler_defaults) -> Path:
    """The teacher saved again with its own ``sampler_defaults``."""
    from justlmd.pipelines import LMDPipeline

    own = tmp_path / "teacher-own"
    LMDPipeline.from_pretrained(str(teacher), sampler_defaults=sampler_defaults).save_pretrained(own)
    return own


def test_guidance_left_out_of_the_config_is_the_teachers_own(tmp_path, synth_dir, teacher):
    own = _teacher_with_defaults(tmp_path, teacher, guidance_scale=3.0, lyrics_guidance_scale=0.0)
    trainer = _distill(tmp_path / "run", synth_dir, own, method="guidance")
    trainer.setup()
    folded = trainer.model.config.distillation
    assert (folded["guidance_scale"], folded["lyrics_guidance_scale"]) == (3.0, 0.0)
    # Named in the config, it wins.
    named = _distill(tmp_path / "run2", synth_dir, own, method="guidance", **{"distill.guidance_scale": 2.5})
    named.setup()
    assert named.model.config.distillation["guidance_scale"] == 2.5
    assert named.model.config.distillation["lyrics_guidance_scale"] == 0.0


def test_a_guidance_interval_named_in_the_config_is_folded_in_and_recorded(tmp_path, synth_dir, teacher):
    from justlmd.pipelines import LMDPipeline

    own = _teacher_with_defaults(tmp_path, teacher, guidance_scale=3.0, guidance_start=0.2)
    # Left out: guidance at every noise level, whatever the teacher's own interval (no record).
    every = _distill(tmp_path / "run0", synth_dir, own, method="guidance")
    every.setup()
    assert every.intervals == ((0.0, 1.0), (0.0, 1.0))
    assert "guidance_start" not in every.model.config.distillation
    assert every.model.config.distillation["guidance_scale"] == 3.0
    # Named: folded in at those noise levels, the lyrics interval following; on the card and record.
    trainer = _distill(
        tmp_path / "run", synth_dir, own, method="guidance", max_steps=1, **{"distill.guidance_start": 0.2}
    )
    trainer.setup()
    rec = trainer.model.config.distillation
    assert (rec["guidance_start"], rec["guidance_end"]) == (0.2, 1.0)
    assert (rec["lyrics_guidance_start"], rec["lyrics_guidance_end"]) == (0.2, 1.0)
    path = trainer.export(summary=trainer.train())
    assert "step); guidance only from 0.2 to 1 of the teacher's steps, " in (path / "README.md").read_text()
    student = LMDPipeline.from_pretrained(str(path))
    assert student.distillation["guidance_start"] == 0.2
    # The student itself samples unguided: the interval is in its weights.
    assert student.sampler_settings()["guidance_start"] == 0.0
    with pytest.raises(ValueError, match="distill.guidance_start"):
        _distill(
            tmp_path / "run3", synth_dir, own, method="guidance", **{"distill.guidance_start": 1.5}
        ).setup()
