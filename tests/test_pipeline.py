"""``LMDPipeline`` and ``justlmd generate`` (``pipelines/``), end to end with a tiny random model.

The denoiser is an 81 k-parameter ``LMDDenoiser`` with its zero-initialised layers (FiLM, output)
re-drawn at random, so its predictions depend on the noisy motion, the time step and the music /
lyrics tokens. Normalisers are fitted on a little random motion and on the test song's music
features, so the decoded dances are in a plausible range. The lyrics encoder is the packaged
MiniLM, loaded once for the module. Audio is synthetic (clicks every 0.5 s over a chord whose
root changes every second), a few seconds long; every call uses 2-4 steps.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import soundfile
import torch

from justlmd.lmd_dataset.core.beat_snap import snap_features_to_beats
from justlmd.lmd_dataset.core.foot_lock import lock_features
from justlmd.lmd_dataset.core.lyrics import LyricLine, LyricsFormatError
from justlmd.lmd_dataset.core.motion import decode_motion, encode_motion, features_to_joints
from justlmd.lmd_dataset.core.music import music_features
from justlmd.lmd_dataset.core.text_encoder import LyricsEncoder
from justlmd.lmd_dataset.normalizer import MotionNormalizer
from justlmd.models import SCHEDULERS, LMDDenoiser, make_scheduler
from justlmd.models.denoiser import LMDDenoiserOutput
from justlmd.pipelines import LMDPipeline, LMDPipelineOutput, load_pipeline
from justlmd.pipelines.pipeline_lmd import window_starts

torch.set_num_threads(1)

SR = 22050
STEPS = 3
TINY = dict(d_model=32, num_layers=2, num_heads=2, ff_dim=64, num_cond_layers=1, dropout=0.0)
LRC = "[ti:test song]\n[00:00.50] hello world\n[00:02.00] raise your hands up high\n[00:03.20] and spin around\n"
LRC_LINES = [
    LyricLine("hello world", 0.5, 2.0),
    LyricLine("raise your hands up high", 2.0, 3.2),
    LyricLine("and spin around", 3.2, 4.0),  # the last line ends at the end of the 4 s audio
]


def song(seconds: float, sr: int = SR, seed: int = 0) -> np.ndarray:
    """(N,) float32 test music: a chord whose root moves every second plus clicks at 120 BPM."""
    rng = np.random.RandomState(seed)
    n = int(round(seconds * sr))
    t = np.arange(n) / sr
    roots = 110.0 * 2 ** (rng.randint(0, 12, size=int(np.ceil(seconds)) + 1) / 12)
    f = roots[(t // 1.0).astype(int)]
    y = 0.15 * (np.sin(2 * np.pi * f * t) + np.sin(2 * np.pi * 1.5 * f * t) + np.sin(2 * np.pi * 2 * f * t))
    click = np.exp(-np.arange(int(0.03 * sr)) / (0.005 * sr)) * rng.randn(int(0.03 * sr))
    for b in np.arange(0.0, seconds, 0.5):
        i = int(b * sr)
        seg = click[: n - i]
        y[i : i + len(seg)] += 0.6 * seg
    return (y / np.abs(y).max() * 0.8).astype(np.float32)


def glide(seconds: float, sr: int = SR) -> np.ndarray:
    """(N,) float32 smooth music without transients: a tone gliding over an octave every 7 s."""
    t = np.arange(int(round(seconds * sr))) / sr
    freq = 220.0 * 2 ** np.sin(2 * np.pi * t / 7.0)
    phase = 2 * np.pi * np.cumsum(freq) / sr
    return (0.5 * np.sin(phase) * (0.6 + 0.4 * np.sin(2 * np.pi * t / 3.0))).astype(np.float32)


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _random_motion_features(frames: int = 240, seed: int = 0) -> np.ndarray:
    """(T, 151) features of a smooth random SMPL motion (for fitting the normaliser)."""
    rng = np.random.RandomState(seed)
    poses = np.cumsum(rng.randn(frames, 72) * 0.02, axis=0) + rng.randn(1, 72) * 0.2
    trans = np.cumsum(rng.randn(frames, 3) * 0.01, axis=0) + np.array([0.0, 0.9, 0.0])
    return encode_motion(poses, trans)


def _tiny_denoiser(seed: int = 0, cls=LMDDenoiser, **config) -> LMDDenoiser:
    torch.manual_seed(seed)
    model = cls(**{**TINY, **config})
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "film" in name or "output_proj" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.05)
    return model.eval()


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module", autouse=True)
def shared_lyrics_encoder():
    """The packaged MiniLM, loaded once: every pipeline of this module (also the ones
    ``from_pretrained`` builds) gets it through ``LyricsEncoder.default``."""
    encoder = LyricsEncoder.default()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(LyricsEncoder, "default", classmethod(lambda cls, device=None: encoder))
        yield encoder


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("pipe_inputs")
    out = {"song4": d / "song4.wav"}
    # FLOAT subtype: reading the file back gives exactly the array that was written.
    soundfile.write(out["song4"], song(4.0), SR, subtype="FLOAT")
    out["lrc"] = d / "song4.lrc"
    out["lrc"].write_text(LRC, encoding="utf-8")
    return out


@pytest.fixture(scope="module")
def normalizers() -> tuple[MotionNormalizer, MotionNormalizer]:
    motion = MotionNormalizer(151).fit(_random_motion_features())
    music = MotionNormalizer(35).fit(music_features(song(6.0), SR))
    return motion, music


@pytest.fixture(scope="module")
def denoiser() -> LMDDenoiser:
    return _tiny_denoiser()


@pytest.fixture
def pipe(denoiser, normalizers) -> LMDPipeline:
    p = LMDPipeline(denoiser, make_scheduler("ddim"), *normalizers)
    p.set_progress_bar_config(disable=True)
    return p


@pytest.fixture(scope="module")
def saved_dir(tmp_path_factory, denoiser, normalizers) -> Path:
    d = tmp_path_factory.mktemp("saved") / "tiny-pipe"
    LMDPipeline(denoiser, make_scheduler("ddim"), *normalizers).save_pretrained(d)
    return d


@pytest.fixture(scope="module")
def audio4() -> np.ndarray:
    return song(4.0)


def _assert_offline() -> None:
    # huggingface_hub reads HF_HUB_OFFLINE once, at import (tests/conftest.py sets it first).
    from huggingface_hub import constants

    assert constants.HF_HUB_OFFLINE


def run(pipe: LMDPipeline, audio, lyrics=LRC, seed: int = 0, **kw) -> LMDPipelineOutput:
    kw.setdefault("num_inference_steps", STEPS)
    if not isinstance(audio, str | os.PathLike | dict):
        kw.setdefault("sampling_rate", SR)
    return pipe(audio, lyrics, generator=gen(seed), **kw)


# ----------------------------------------------------------------------------- outputs


def test_output_types_shapes_dtypes_and_consistency(pipe, audio4):
    t = 120  # 4 s at 30 fps
    outs = {ot: run(pipe, audio4, output_type=ot) for ot in ("smpl", "np", "pt", "joints", "features")}
    for ot in ("smpl", "np"):
        o = outs[ot]
        assert isinstance(o, LMDPipelineOutput) and o.fps == 30 and o.start == 0.0
        for name, shape in (
            ("poses", (1, t, 72)),
            ("trans", (1, t, 3)),
            ("joints", (1, t, 24, 3)),
            ("features", (1, t, 151)),
        ):
            v = getattr(o, name)
            assert isinstance(v, np.ndarray) and v.dtype == np.float32 and v.shape == shape, (ot, name)
            assert np.isfinite(v).all()
    pt = outs["pt"]
    for name in ("poses", "trans", "joints", "features"):
        v = getattr(pt, name)
        assert isinstance(v, torch.Tensor) and v.dtype == torch.float32
        np.testing.assert_array_equal(v.numpy(), getattr(outs["np"], name))
    assert outs["joints"].poses is None and outs["joints"].trans is None and outs["joints"].features is None
    assert outs["joints"].joints.shape == (1, t, 24, 3) and outs["joints"].joints.dtype == np.float32
    assert outs["features"].poses is None and outs["features"].joints is None
    assert outs["features"].features.shape == (1, t, 151) and outs["features"].features.dtype == np.float32

    # Every output type carries the same dance, and the SMPL fields decode the features.
    o = outs["np"]
    np.testing.assert_array_equal(o.features, outs["smpl"].features)
    # output_type "features" is the raw model output; the motion outputs carry its dance snapped
    # to the beats the pipeline tracked, then foot-locked.
    raw = torch.as_tensor(outs["features"].features)
    snapped, _ = snap_features_to_beats(raw, (outs["features"].beats - o.start) * 30.0)
    np.testing.assert_array_equal(o.features, lock_features(snapped).numpy())
    np.testing.assert_array_equal(o.joints, outs["joints"].joints)
    poses, trans = decode_motion(o.features[0].astype(np.float64))
    np.testing.assert_allclose(o.poses[0], poses, atol=1e-5)
    np.testing.assert_allclose(o.trans[0], trans, atol=1e-6)
    np.testing.assert_allclose(o.joints[0], features_to_joints(o.features[0].astype(np.float64)), atol=1e-5)
    # In a plausible range thanks to the fitted normaliser: the pelvis within a few metres.
    assert np.abs(o.trans).max() < 5.0
    motion = o.motion(0)
    assert motion.num_frames == t and motion.fps == 30
    np.testing.assert_allclose(motion.joints(), o.joints[0], atol=1e-4)
    with pytest.raises(ValueError, match="no SMPL"):
        outs["joints"].motion(0)


def test_beat_snap_retimes_the_dance_onto_the_tracked_beats(pipe, audio4):
    on = run(pipe, audio4, foot_lock=False, pop_guard=False)
    off = run(pipe, audio4, foot_lock=False, pop_guard=False, beat_snap=False)
    raw = run(pipe, audio4, output_type="features")
    np.testing.assert_array_equal(off.features, raw.features)  # off: the model's own timing
    beats = (on.beats - on.start) * 30.0
    want, anchors = snap_features_to_beats(torch.as_tensor(raw.features), beats)
    assert len(anchors[0]) > 0  # the click track's beats: there is something to snap to
    np.testing.assert_array_equal(on.features, want.numpy())
    assert not np.array_equal(on.features, off.features)
    np.testing.assert_array_equal(on.features[:, 0], off.features[:, 0])  # the ends stay
    np.testing.assert_array_equal(on.features[:, -1], off.features[:, -1])
    with pytest.raises(ValueError, match="beat_snap must be True or False"):
        run(pipe, audio4, beat_snap="yes")


def test_return_dict_false_is_the_output_as_a_tuple(pipe, audio4):
    ref = run(pipe, audio4)
    tup = run(pipe, audio4, return_dict=False)
    assert isinstance(tup, tuple) and len(tup) == len(ref.to_tuple())
    for a, b in zip(tup, ref.to_tuple()):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b


def test_interrupt_num_timesteps_guidance_scale_and_callback_objects(pipe, audio4):
    from diffusers.callbacks import MultiPipelineCallbacks, PipelineCallback

    seen = []

    def stop_after_two(p, i, t, kw):
        seen.append((i, p.num_timesteps, p.guidance_scale))
        if i == 1:
            p._interrupt = True
        return kw

    out = run(pipe, audio4, num_inference_steps=4, guidance_scale=1.5, callback_on_step_end=stop_after_two)
    assert [s[0] for s in seen] == [0, 1] and seen[0][1:] == (4, 1.5)
    assert pipe.interrupt and np.isfinite(out.features).all()  # the last x0 estimate
    full = run(pipe, audio4, num_inference_steps=4, guidance_scale=1.5)
    assert not pipe.interrupt and not np.allclose(out.features, full.features)

    class Count(PipelineCallback):
        tensor_inputs = ["latents", "x0"]

        def callback_fn(self, pipeline, step_index, timestep, callback_kwargs):
            seen.append(sorted(callback_kwargs))
            return callback_kwargs

    seen.clear()
    run(pipe, audio4, callback_on_step_end=MultiPipelineCallbacks([Count(), Count()]))
    assert seen and all(k == ["latents", "x0"] for k in seen) and len(seen) == 2 * STEPS


def test_guidance_start_and_end_guide_only_those_steps(pipe, audio4):
    rows = []  # rows of each denoiser forward pass (4 s: one window)
    hook = pipe.denoiser.register_forward_hook(lambda m, args, out: rows.append(args[0].shape[0]))
    try:
        every = run(pipe, audio4, num_inference_steps=10, output_type="features").features
        assert rows == [3] * 10  # full, music-only and unconditional rows at every step
        rows.clear()
        same = run(
            pipe, audio4, num_inference_steps=10, output_type="features", guidance_start=0.0, guidance_end=1.0
        )
        assert rows == [3] * 10 and np.array_equal(same.features, every)
        rows.clear()
        part = run(
            pipe, audio4, num_inference_steps=10, output_type="features", guidance_start=0.2, guidance_end=0.7
        )
        assert rows == [
            1,
            1,
            3,
            3,
            3,
            3,
            3,
            1,
            1,
            1,
        ]  # diffusers' guider rule: int(0.2*10) <= i < int(0.7*10)
        assert not np.allclose(part.features, every)
        # An interval holding no step of a 10-step run: the conditional prediction alone.
        none = run(
            pipe,
            audio4,
            num_inference_steps=10,
            output_type="features",
            guidance_start=0.01,
            guidance_end=0.05,
        )
        plain = run(
            pipe,
            audio4,
            num_inference_steps=10,
            output_type="features",
            guidance_scale=1.0,
            lyrics_guidance_scale=0.0,
        )
        assert np.array_equal(none.features, plain.features)
        # The lyrics term on its own interval: outside the music one a step runs the full and
        # music-only rows (g = 1, g_l on); outside its own, the full and unconditional rows.
        rows.clear()
        words_early = run(
            pipe, audio4, num_inference_steps=10, output_type="features",
            guidance_start=0.2, lyrics_guidance_start=0.0,
        )  # fmt: skip
        assert rows == [2, 2] + [3] * 8
        music_only_late = run(
            pipe, audio4, num_inference_steps=10, output_type="features", guidance_start=0.2
        )
        assert not np.allclose(words_early.features, music_only_late.features)
        rows.clear()
        run(pipe, audio4, num_inference_steps=10, output_type="features", lyrics_guidance_end=0.5)
        assert rows == [3] * 5 + [2] * 5
        # The lyrics interval defaults to the music one: naming the same interval changes nothing.
        named = run(
            pipe, audio4, num_inference_steps=10, output_type="features", guidance_start=0.2, guidance_end=0.7,
            lyrics_guidance_start=0.2, lyrics_guidance_end=0.7,
        )  # fmt: skip
        assert np.array_equal(named.features, part.features)
    finally:
        hook.remove()


def test_a_model_folder_carries_its_own_sampler_defaults(pipe, denoiser, normalizers, audio4, tmp_path):
    own = {"guidance_scale": 3.0, "lyrics_guidance_scale": 0.0, "guidance_start": 0.2}
    folder = tmp_path / "own-defaults"
    LMDPipeline(denoiser, make_scheduler("ddim"), *normalizers, sampler_defaults=own).save_pretrained(folder)
    assert json.loads((folder / "model_index.json").read_text())["sampler_defaults"] == own
    loaded = LMDPipeline.from_pretrained(folder)
    loaded.set_progress_bar_config(disable=True)
    assert loaded.sampler_defaults == own
    assert loaded.sampler_settings(10) == {
        "num_inference_steps": 10, "guidance_scale": 3.0, "lyrics_guidance_scale": 0.0, "eta": 1.0,
        "guidance_start": 0.2, "guidance_end": 1.0, "lyrics_guidance_start": 0.2, "lyrics_guidance_end": 1.0,
    }  # fmt: skip
    rows = []
    hook = loaded.denoiser.register_forward_hook(lambda m, args, out: rows.append(args[0].shape[0]))
    try:
        mine = run(loaded, audio4, num_inference_steps=10, output_type="features").features
    finally:
        hook.remove()
    # Unguided for the first 2 steps, then the full and unconditional rows (g_l = 0: no music-only row).
    assert rows == [1, 1] + [2] * 8
    same = run(loaded, audio4, num_inference_steps=10, output_type="features", **own).features
    np.testing.assert_array_equal(mine, same)
    assert not np.allclose(mine, run(pipe, audio4, num_inference_steps=10, output_type="features").features)
    # What a call names wins over the folder's defaults; the rest stay the folder's.
    every = run(loaded, audio4, num_inference_steps=10, output_type="features", guidance_start=0.0).features
    ref = run(
        loaded, audio4, num_inference_steps=10, output_type="features",
        guidance_scale=3.0, lyrics_guidance_scale=0.0, guidance_start=0.0,
    ).features  # fmt: skip
    np.testing.assert_array_equal(every, ref)
    assert not np.allclose(every, mine)
    # from_pretrained(..., sampler_defaults=...) replaces the folder's, as diffusers' pipeline options do.
    plain = LMDPipeline.from_pretrained(folder, sampler_defaults=None)
    assert plain.sampler_defaults == {} and plain.sampler_settings()["guidance_scale"] == 2.0
    assert pipe.sampler_defaults == {}  # a pipeline that sets none: the project's defaults


@pytest.mark.parametrize(
    "bad, message",
    [
        (
            {"guidance": 3.0},
            r"sampler_defaults: unknown key 'guidance' \(expected some of num_inference_steps",
        ),
        ({"guidance_scale": float("nan")}, r"sampler_defaults\['guidance_scale'\] must be a finite number"),
        ({"num_inference_steps": 0}, r"sampler_defaults\['num_inference_steps'\] must be >= 1"),
        ({"eta": -1}, r"sampler_defaults\['eta'\] must be >= 0"),
        (
            {"guidance_start": 1.0},
            r"sampler_defaults\['guidance_start'\] < sampler_defaults\['guidance_end'\]",
        ),
        ("g=3", r"sampler_defaults must be a dict or None, got str"),
    ],
)
def test_bad_sampler_defaults_are_refused_when_the_pipeline_is_built(denoiser, normalizers, bad, message):
    with pytest.raises(ValueError, match=message):
        LMDPipeline(denoiser, make_scheduler("ddim"), *normalizers, sampler_defaults=bad)


def test_a_student_takes_sampler_defaults_for_its_steps_and_eta_only(normalizers, tmp_path):
    student = _tiny_denoiser(
        distillation={"method": "guidance", "guidance_scale": 2.0, "num_inference_steps": 4}
    )
    for key, value in (("guidance_scale", 3.0), ("guidance_start", 0.2), ("lyrics_guidance_scale", 0.0)):
        with pytest.raises(ValueError, match=rf"sampler_defaults\['{key}'\]: a distilled student's guidance"):
            LMDPipeline(student, make_scheduler("ddim"), *normalizers, sampler_defaults={key: value})
    assert (
        LMDPipeline(student, make_scheduler("ddim"), *normalizers).sampler_settings()["num_inference_steps"]
        == 4
    )
    own = {"num_inference_steps": 6, "eta": 0.25}
    LMDPipeline(student, make_scheduler("ddim"), *normalizers, sampler_defaults=own).save_pretrained(tmp_path)
    pipe = LMDPipeline.from_pretrained(str(tmp_path))
    got = pipe.sampler_settings()
    assert (got["num_inference_steps"], got["eta"], got["guidance_scale"]) == (6, 0.25, 2.0)
    assert pipe.sampler_settings(num_inference_steps=3)["num_inference_steps"] == 3


def test_datasets_audio_decoder_and_dict_are_accepted(pipe, audio4, files):
    class DecoderLike:  # what datasets >= 4 returns for an Audio column
        def __getitem__(self, key):
            return {"array": audio4, "sampling_rate": SR}[key]

    ref = run(pipe, audio4)
    a = pipe(DecoderLike(), LRC, num_inference_steps=STEPS, generator=gen(0))
    b = pipe({"array": audio4, "sampling_rate": SR}, LRC, num_inference_steps=STEPS, generator=gen(0))
    np.testing.assert_array_equal(a.features, ref.features)
    np.testing.assert_array_equal(b.features, ref.features)
    from torchcodec.decoders import AudioDecoder

    c = pipe(AudioDecoder(str(files["song4"])), LRC, num_inference_steps=STEPS, generator=gen(0))
    np.testing.assert_allclose(c.features, ref.features, atol=1e-4)
    with pytest.raises(TypeError, match="audio decoder"):
        pipe(object(), LRC, num_inference_steps=STEPS)


def test_from_pretrained_in_half_precision_keeps_the_normalisers_float32(saved_dir):
    from diffusers import DiffusionPipeline

    ref = LMDPipeline.from_pretrained(saved_dir)
    loaders = (
        lambda d: LMDPipeline.from_pretrained(d, torch_dtype=torch.bfloat16),
        lambda d: DiffusionPipeline.from_pretrained(d, dtype=torch.bfloat16, trust_remote_code=True),
        lambda d: LMDPipeline.from_pretrained(d).to(torch.bfloat16),
    )
    for loader in loaders:
        p = loader(saved_dir)
        assert p.denoiser.dtype == torch.bfloat16
        assert p.normalizer.data_min.dtype == torch.float32
        assert p.music_normalizer.data_min.dtype == torch.float32
        torch.testing.assert_close(p.normalizer.data_min, ref.normalizer.data_min, rtol=0, atol=0)
        torch.testing.assert_close(p.normalizer.data_max, ref.normalizer.data_max, rtol=0, atol=0)


def test_saved_folders_hold_no_local_path(saved_dir):
    index = json.loads((saved_dir / "model_index.json").read_text())
    assert "_name_or_path" not in index
    assert str(saved_dir.parent) not in (saved_dir / "model_index.json").read_text()


def test_num_dances_per_prompt(pipe, audio4):
    out = run(pipe, audio4, num_dances_per_prompt=2)
    assert out.poses.shape == (2, 120, 72) and out.joints.shape == (2, 120, 24, 3)
    assert out.features.shape == (2, 120, 151)
    assert not np.allclose(out.features[0], out.features[1], atol=1e-3)
    # One generator per dance works as well.
    out2 = pipe(
        audio4,
        LRC,
        sampling_rate=SR,
        num_inference_steps=STEPS,
        num_dances_per_prompt=2,
        generator=[gen(0), gen(1)],
    )
    assert out2.features.shape == (2, 120, 151) and np.isfinite(out2.features).all()


def test_seed_reproducibility(pipe, audio4):
    a = run(pipe, audio4, seed=3)
    b = run(pipe, audio4, seed=3)
    c = run(pipe, audio4, seed=4)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert np.abs(a.features - c.features).max() > 1e-3


def test_latents_start_the_dance_from_the_callers_noise(pipe, audio4):
    # diffusers' latents=: the noise the generator would draw first gives the same dance (the
    # generator then draws only the sampler's step noise); other noise another dance; a wrong
    # shape is an error that says the shape this excerpt needs.
    frames = 4 * 30
    g = gen(3)
    noise = torch.randn((2, frames, 151), generator=g)
    a = run(pipe, audio4, seed=3, num_dances_per_prompt=2)
    b = pipe(
        audio4,
        LRC,
        sampling_rate=SR,
        num_inference_steps=STEPS,
        num_dances_per_prompt=2,
        latents=noise,
        generator=g,
    )
    np.testing.assert_array_equal(a.features, b.features)
    c = pipe(
        audio4, LRC, sampling_rate=SR, num_inference_steps=STEPS, num_dances_per_prompt=2, latents=-noise
    )
    assert np.abs(a.features - c.features).max() > 1e-3
    with pytest.raises(
        ValueError,
        match=r"latents must have shape .* = \(1, 120, 151\) .*120 frames = 4.00 s.*got \(1, 60, 151\)",
    ):
        pipe(audio4, None, sampling_rate=SR, num_inference_steps=STEPS, latents=torch.zeros(1, 60, 151))
    with pytest.raises(ValueError, match="latents hold NaN"):
        pipe(
            audio4,
            None,
            sampling_rate=SR,
            num_inference_steps=STEPS,
            latents=torch.full((1, frames, 151), float("nan")),
        )


def test_conditions_change_the_dance(pipe, audio4):
    base = run(pipe, audio4, seed=0)
    no_lyrics = run(pipe, audio4, lyrics=None, seed=0)
    other_music = run(pipe, song(4.0, seed=7), seed=0)
    assert np.abs(base.features - no_lyrics.features).max() > 1e-4
    assert np.abs(base.features - other_music.features).max() > 1e-4


def test_save_load_round_trip_offline(pipe, saved_dir, audio4):
    _assert_offline()
    files = sorted(p.relative_to(saved_dir).as_posix() for p in saved_dir.rglob("*") if p.is_file())
    assert "model_index.json" in files
    for component in ("denoiser", "scheduler", "normalizer", "music_normalizer"):
        assert any(f.startswith(component + "/") for f in files), (component, files)
    assert not any(f.startswith(("text_encoder", "tokenizer")) for f in files), files
    # The only code file: diffusers' custom-pipeline pointer, a one-line import of this package.
    from justlmd.pipelines.pipeline_lmd import PIPELINE_SHIM

    assert (saved_dir / "lmd_pipeline.py").read_text() == PIPELINE_SHIM
    weights = [f for f in files if not f.endswith((".json", ".txt", ".md")) and f != "lmd_pipeline.py"]
    assert weights and all(f.endswith(".safetensors") for f in weights), files
    assert not any(f.endswith((".bin", ".pkl", ".pickle", ".pt", ".ckpt")) for f in files)
    # The packaged MiniLM (~90 MB) is not copied: the whole folder is the tiny model only.
    assert sum((saved_dir / f).stat().st_size for f in files) < 2_000_000

    loaded = LMDPipeline.from_pretrained(saved_dir)
    loaded.set_progress_bar_config(disable=True)
    assert isinstance(loaded.denoiser, LMDDenoiser) and isinstance(loaded.normalizer, MotionNormalizer)
    assert type(loaded.scheduler) is type(pipe.scheduler)
    assert loaded.scheduler.config.prediction_type == "sample"
    assert loaded.text_encoder is None
    a = run(pipe, audio4, seed=5)
    b = run(loaded, audio4, seed=5)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.poses, b.poses)


# ----------------------------------------------------------------------------- schedulers


@pytest.mark.parametrize("name", ["ddpm", "ddim", "dpmsolver", "unipc", "euler"])
def test_schedulers_run(pipe, audio4, name):
    pipe.scheduler = make_scheduler(name)
    out = run(pipe, audio4, output_type="features", num_inference_steps=4)
    assert out.features.shape == (1, 120, 151) and np.isfinite(out.features).all()
    assert np.abs(out.features).max() < 1e3

    # Swapped the diffusers way, from the pipeline's current scheduler config.
    for other in SCHEDULERS.values():
        pipe.scheduler = other.from_config(pipe.scheduler.config)
        assert pipe.scheduler.config.prediction_type == "sample"
        out = run(pipe, audio4, output_type="features", num_inference_steps=2, duration=2.0)
        assert out.features.shape == (1, 60, 151) and np.isfinite(out.features).all(), other.__name__


# ----------------------------------------------------------------------------- audio inputs


def test_audio_input_kinds_agree(pipe, files, audio4):
    y, sr = soundfile.read(files["song4"], dtype="float32")
    np.testing.assert_array_equal(y, audio4)
    ref = run(pipe, audio4)
    inputs = {
        "path str": (str(files["song4"]), None),
        "Path": (files["song4"], None),
        "stereo (2, N)": (np.stack([y, y]), SR),
        "stereo (N, 2)": (np.stack([y, y], axis=1), SR),
        "torch": (torch.from_numpy(y), SR),
        "dict": ({"array": y, "sampling_rate": SR}, None),
    }
    for what, (audio, rate) in inputs.items():
        out = pipe(audio, LRC, sampling_rate=rate, num_inference_steps=STEPS, generator=gen(0))
        assert out.features.shape == ref.features.shape, what
        np.testing.assert_array_equal(out.features, ref.features, err_msg=what)


def test_audio_sample_rates_and_formats_give_same_frames(pipe, tmp_path):
    for sr in (16000, 44100):
        out = pipe(song(4.0, sr), None, sampling_rate=sr, num_inference_steps=2, output_type="features")
        assert out.features.shape == (1, 120, 151), sr
    flac = tmp_path / "song.flac"
    soundfile.write(flac, song(4.0), SR)
    out = pipe(str(flac), None, num_inference_steps=2, output_type="features")
    assert out.features.shape == (1, 120, 151)


def test_start_and_duration_frames(pipe, audio4):
    # T = floor(duration * 30): 2.59 s -> 77 frames (77.7), not round()'s 78.
    out = run(pipe, audio4, start=1.0, duration=2.59, output_type="features")
    assert out.features.shape[1] == 77 and out.start == 1.0
    out = run(pipe, audio4, start=1.5, output_type="features")  # to the end: 2.5 s
    assert out.features.shape[1] == 75
    with pytest.warns(UserWarning, match="runs past the end"):
        out = run(pipe, audio4, start=2.0, duration=5.0, output_type="features")
    assert out.features.shape[1] == 60
    # Lyrics keep the audio's clock whatever the excerpt; only lines sung during it are returned.
    assert [ln.start for ln in out.lyrics] == [2.0, 3.2]


def test_music_features_are_sliced_from_the_whole_track(pipe, audio4, normalizers):
    cond = pipe.encode_conditions(audio4, SR, [], start=1.0, num_frames=60)
    full = normalizers[1].normalize(torch.from_numpy(music_features(audio4, SR)))
    assert cond.music.shape == (1, 60, 35) and cond.lyrics is None
    torch.testing.assert_close(cond.music[0], full[30:90])
    cond = pipe.encode_conditions(audio4, SR, LRC_LINES, start=1.0, num_frames=60)
    # Frame f is the instant 1 + f / 30 s: "hello world" until 2.0 s (frame 30), then line 2.
    active = cond.lyrics_active[0]
    assert active.all()
    assert torch.equal(cond.lyrics[0, 0], cond.lyrics[0, 29])
    assert not torch.equal(cond.lyrics[0, 29], cond.lyrics[0, 30])


def test_an_audio_path_decodes_only_the_excerpt_and_its_music_context(pipe, tmp_path, monkeypatch):
    """A 4 s excerpt from 20 s of a 40 s file: the pipeline reads [10, 34) s (the excerpt and
    EXCERPT_CONTEXT_S = 10 s each side), and its music features are those of the whole array
    analysed with the same context (and of whole-track features where the window is the track)."""
    import justlmd.lmd_dataset.core.music as music_mod
    import justlmd.pipelines.pipeline_lmd as pl

    y = song(40.0, seed=3)
    path = tmp_path / "long.wav"
    soundfile.write(path, y, SR, subtype="FLOAT")
    spans = []
    real = music_mod.load_audio_span

    def spy(p, a, b, mono=True):
        spans.append((a, b))
        return real(p, a, b, mono=mono)

    monkeypatch.setattr(pl, "load_audio_span", spy)
    seen = []
    original = LMDPipeline.encode_conditions

    def capture(self, *a, **k):
        cond = original(self, *a, **k)
        seen.append(cond.music)
        return cond

    monkeypatch.setattr(LMDPipeline, "encode_conditions", capture)
    out = run(pipe, str(path), None, start=20.0, duration=4.0, output_type="features")
    assert out.features.shape[1] == 120 and out.start == 20.0
    assert spans == [(10.0, 34.0)]
    whole = original(pipe, y, SR, [], 20.0, 120)  # the whole array, same context
    torch.testing.assert_close(seen[0], whole.music)
    # too short a file is named with its length, from the header alone
    short = tmp_path / "short.wav"
    soundfile.write(short, y[: SR // 2], SR)
    with pytest.raises(ValueError, match=r"short\.wav is 0\.50 s long"):
        run(pipe, str(short), None)


def test_the_output_carries_the_beats_the_model_heard(pipe, audio4):
    from justlmd.lmd_dataset.core.music import BEAT, EXCERPT_CONTEXT_S, music_features_at

    out = run(pipe, audio4, start=0.5, duration=3.0)
    feats = music_features_at(audio4, SR, 0.5, 90, context=EXCERPT_CONTEXT_S, recipe=pipe.music_recipe)
    want = 0.5 + np.flatnonzero(feats[:, BEAT][:, 0] > 0.5) / 30.0
    np.testing.assert_allclose(out.beats, want)
    assert out.beats.size >= 4 and np.all((out.beats >= 0.5) & (out.beats < 3.5))  # clicks every 0.5 s
    assert abs(float(np.median(np.diff(out.beats))) - 0.5) < 0.05  # the click track's beat


def test_a_prepared_excerpt_dances_the_same_without_decoding_again(pipe, files, monkeypatch):
    import justlmd.pipelines.pipeline_lmd as pl

    song_path = files["song4"]
    direct = run(pipe, str(song_path), lyrics=str(files["lrc"]), start=0.5, duration=2.5)
    ex = pl.prepare_excerpt(str(song_path), str(files["lrc"]), start=0.5, duration=2.5)
    assert ex.num_frames == 75 and ex.start == 0.5 and len(ex.lines) == len(LRC_LINES)
    assert ex.channels is not None and ex.channels.shape[-1] == ex.y.shape[-1]  # the span, for a video
    # Given the Excerpt, the call decodes and parses nothing more, and dances the same.
    monkeypatch.setattr(pl, "load_audio_span", lambda *a, **k: pytest.fail("decoded again"))
    monkeypatch.setattr(pl, "audio_duration", lambda *a, **k: pytest.fail("read the header again"))
    monkeypatch.setattr(pl, "lyrics_from_any", lambda *a, **k: pytest.fail("parsed again"))
    again = pipe(ex, num_inference_steps=STEPS, generator=gen(0))
    np.testing.assert_array_equal(direct.features, again.features)
    assert again.start == 0.5 and [ln.text for ln in again.lyrics] == [ln.text for ln in direct.lyrics]
    with pytest.raises(
        ValueError, match="prepared Excerpt, which already holds its lyrics.*leave lyrics out"
    ):
        pipe(ex, LRC, num_inference_steps=STEPS)
    with pytest.raises(ValueError, match=r"prepared Excerpt of 0.5-3 s: leave start= and duration= out"):
        pipe(ex, start=1.0, num_inference_steps=STEPS)


# ----------------------------------------------------------------------------- lyrics inputs


def test_lyrics_input_kinds(pipe, files, audio4):
    ref = run(pipe, audio4, lyrics=LRC)
    assert ref.lyrics == LRC_LINES
    kinds = {
        "LRC path": str(files["lrc"]),
        "LRC Path": files["lrc"],
        "tuples": [(ln.text, ln.start, ln.end) for ln in LRC_LINES],
        "dicts": [{"text": ln.text, "start": ln.start, "end": ln.end} for ln in LRC_LINES],
        "LyricLine": list(LRC_LINES),
    }
    for what, lyrics in kinds.items():
        out = run(pipe, audio4, lyrics=lyrics)
        assert out.lyrics == LRC_LINES, what
        np.testing.assert_array_equal(out.features, ref.features, err_msg=what)

    with pytest.warns(UserWarning, match="no timestamps"):
        out = run(pipe, audio4, lyrics=["hello world", "raise your hands", "spin"])
    assert [(ln.text, ln.start, ln.end) for ln in out.lyrics] == [
        ("hello world", 0.0, 4 / 3),
        ("raise your hands", 4 / 3, 8 / 3),
        ("spin", 8 / 3, 4.0),
    ]
    with pytest.warns(UserWarning, match="no timestamps"):
        out = run(pipe, audio4, lyrics="hello world\nraise your hands\n")
    assert [ln.text for ln in out.lyrics] == ["hello world", "raise your hands"]

    out = run(pipe, audio4, lyrics=None)
    assert out.lyrics == []


# ----------------------------------------------------------------------------- long form


def _frame_jumps(joints: np.ndarray) -> np.ndarray:
    """(T, 24, 3) -> (T - 1,): the largest joint displacement from frame f to f + 1 (metres)."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=-1)


def test_long_form_60s_has_no_seams(normalizers):
    """60 s in one call: 1800 frames, and no jump where windows begin or end.

    The random model here ignores its noisy input (``input_proj`` zeroed), so its dance is a
    deterministic function of the music, as a trained model's mostly is, and the windows disagree
    wherever they overlap; the jump statistics then measure the stitching. (With an untrained model
    that follows its noise, every frame-to-frame jump is noise and the largest of the 44 boundary
    jumps is 1.8-3.9x the median (over model and noise seeds) with or without seams, so the check could not tell.) Measured when
    this test was written, over model seeds 0-5: boundary max / median 0.8-1.4 and largest jump
    anywhere / median 1.8-2.4 with the pipeline's blending; with the blend weights replaced
    (model seeds 0-2): 210-240x for a naive concatenation, 21-26x with 5-frame ramps, 129x for
    uniform weights, 100-130x (anywhere) for a hard cut mid-overlap.
    """
    model = _tiny_denoiser()
    with torch.no_grad():
        model.input_proj.weight.zero_()
    music_norm = MotionNormalizer(35).fit(music_features(glide(6.0), SR))
    p = LMDPipeline(model, make_scheduler("ddim"), normalizers[0], music_norm)
    p.set_progress_bar_config(disable=True)
    out = p(
        glide(60.0), None, sampling_rate=SR, num_inference_steps=2, generator=gen(0), output_type="joints"
    )
    joints = out.joints[0]
    assert joints.shape == (1800, 24, 3) and np.isfinite(joints).all()
    window = p.window_frames
    starts = window_starts(1800, window, window // 2)
    assert len(starts) == 23
    jumps = _frame_jumps(joints)
    median = np.median(jumps)
    assert median > 1e-4  # the dance moves
    # Transitions where a window begins (s - 1 -> s) or ends (e - 1 -> e).
    edges = sorted({s - 1 for s in starts[1:]} | {s + window - 1 for s in starts[:-1]})
    ratio = jumps[edges].max() / median
    assert ratio <= 2.0, f"seam: boundary jump {jumps[edges].max():.4f} m = {ratio:.2f} x the median"
    # Nor a seam anywhere inside the overlaps.
    assert jumps.max() <= 3.0 * median, f"largest jump {jumps.max() / median:.2f} x the median"


def test_patched_denoiser_any_length(normalizers):
    """A denoiser with temporal patches (3 frames per token) on lengths that are not multiples of 3,
    in one window and across windows (an irregular last window at frame 161 - 150 = 11)."""
    p = LMDPipeline(_tiny_denoiser(patch_size=3), make_scheduler("ddim"), *normalizers)
    p.set_progress_bar_config(disable=True)
    audio = song(6.0)
    for duration, frames in ((2.5, 75), (4.9, 147), (5.37, 161)):
        out = p(
            audio,
            LRC,
            sampling_rate=SR,
            num_inference_steps=2,
            generator=gen(0),
            duration=duration,
            output_type="features",
        )
        assert out.features.shape == (1, frames, 151) and np.isfinite(out.features).all(), duration


def test_window_batch_size_does_not_change_the_result(pipe):
    audio = song(8.0)  # 240 frames: windows at 0, 75, 90
    a = pipe(
        audio,
        LRC,
        sampling_rate=SR,
        num_inference_steps=2,
        generator=gen(0),
        output_type="features",
        window_batch_size=1,
    )
    b = pipe(
        audio,
        LRC,
        sampling_rate=SR,
        num_inference_steps=2,
        generator=gen(0),
        output_type="features",
        window_batch_size=16,
    )
    np.testing.assert_allclose(a.features, b.features, atol=1e-4)


class _FrameIndexNormalizer(MotionNormalizer):
    """Music "normaliser" that writes the absolute frame index into channel 0 (so a stub
    denoiser can tell which window it is looking at); the other channels are 0."""

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.zeros_like(x)
        out[..., 0] = torch.arange(x.shape[-2], dtype=x.dtype, device=x.device)
        return out


class _WindowConstantDenoiser(LMDDenoiser):
    """Predicts one constant x0 per window: ``+A`` for even windows, ``-A`` for odd ones."""

    amplitude = 3.0
    # No condition cache: the samplers then call forward with the raw (frame-index) music.
    encode_condition = None
    starts: dict[int, int] = {}

    def forward(
        self,
        sample,
        timestep,
        music=None,
        lyrics=None,
        lyrics_active=None,
        padding_mask=None,
        drop_music=None,
        drop_lyrics=None,
        return_dict=True,
    ):
        first = music[:, 0, 0].round().long().tolist()  # absolute frame of each row's first frame
        sign = torch.tensor([(-1.0) ** self.starts[f] for f in first], dtype=sample.dtype)
        out = (self.amplitude * sign)[:, None, None].expand_as(sample).clone()
        return LMDDenoiserOutput(sample=out) if return_dict else (out,)


def test_long_form_blends_windows_smoothly():
    """Mechanism test: windows that disagree completely are still stitched without a jump."""
    seconds, frames = 12.0, 360
    window = 150
    hop = window // 2
    starts = window_starts(frames, window, hop)
    assert starts == [0, 75, 150, 210]  # regular overlaps and an irregular last window
    stub = _tiny_denoiser(cls=_WindowConstantDenoiser)
    stub.starts = {s: k for k, s in enumerate(starts)}
    # "leading" DDIM ends on t = 0 -> alpha = 1, so the output is exactly the last blended x0.
    sched = make_scheduler("ddim", timestep_spacing="leading")
    stub_pipe = LMDPipeline(stub, sched, MotionNormalizer(151), _FrameIndexNormalizer(35))
    stub_pipe.set_progress_bar_config(disable=True)
    assert stub_pipe.window_frames == window
    out = stub_pipe(
        song(seconds),
        None,
        sampling_rate=SR,
        num_inference_steps=3,
        generator=gen(0),
        output_type="features",
        window_batch_size=3,
    )
    x = out.features[0, :, 0]  # the identity normaliser: features = latents
    a = _WindowConstantDenoiser.amplitude
    consts = np.array([a * (-1.0) ** k for k in range(len(starts))])

    # Frames that only one window covers keep that window's value: nothing is flattened.
    np.testing.assert_allclose(x[:hop], consts[0], atol=1e-5)
    np.testing.assert_allclose(x[starts[-2] + window :], consts[-1], atol=1e-5)
    assert x.max() - x.min() > 1.9 * a
    np.testing.assert_allclose(out.features[0], np.repeat(x[:, None], 151, axis=1), atol=1e-5)

    naive = np.concatenate([np.full(e - s, c) for s, e, c in zip(starts, starts[1:] + [frames], consts)])
    offset = np.abs(np.diff(consts)).max()  # 2 A
    assert np.abs(np.diff(naive)).max() == pytest.approx(offset)
    ramp = window - hop
    step = np.abs(np.diff(x)).max()
    assert step <= offset / ramp * 1.05, (
        f"largest per-frame change {step:.4f} > offset / ramp = {offset / ramp:.4f}"
    )


# ----------------------------------------------------------------------------- bad input


def test_bad_audio(pipe, tmp_path):
    with pytest.warns(UserWarning, match="silent"):
        out = pipe(np.zeros(4 * SR, np.float32), LRC, sampling_rate=SR, num_inference_steps=2)
    assert np.isfinite(out.poses).all() and out.poses.shape == (1, 120, 72)
    with pytest.raises(ValueError, match=r"0\.50 s long; at least 1 s"):
        pipe(song(0.5), None, sampling_rate=SR)
    short = tmp_path / "short.wav"
    soundfile.write(short, song(0.5), SR)
    with pytest.raises(ValueError, match=r"short\.wav is 0\.50 s long"):
        pipe(str(short), None)
    with pytest.raises(ValueError, match="empty"):
        pipe(np.zeros(0, np.float32), None, sampling_rate=SR)
    nan = song(3.0)
    nan[1000] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pipe(nan, None, sampling_rate=SR)
    with pytest.raises(ValueError, match="sampling_rate"):
        pipe(song(3.0), None)
    with pytest.raises(ValueError, match="sampling_rate"):
        pipe({"array": song(3.0)}, None)
    with pytest.raises(ValueError, match="sampling_rate must be positive"):
        pipe(song(3.0), None, sampling_rate=0)
    with pytest.raises(ValueError, match="shape"):
        pipe(np.zeros((2, 2, SR * 2), np.float32), None, sampling_rate=SR)
    with pytest.raises(FileNotFoundError, match="missing.wav"):
        pipe(str(tmp_path / "missing.wav"), None)
    with pytest.raises(TypeError, match="audio must be"):
        pipe([0.0] * SR * 2, None, sampling_rate=SR)


def test_bad_lyrics(pipe, audio4):
    with pytest.raises(ValueError, match=r"9\.000 s.*beyond.*4\.000 s"):
        run(pipe, audio4, lyrics=[("hello", 0.5, 1.0), ("too late", 9.0, 10.0)])
    with pytest.raises(ValueError, match=r"line 2.*late"):
        run(pipe, audio4, lyrics="[00:00.50] hello\n[00:09.00] late\n")
    with pytest.raises(ValueError, match="negative"):
        run(pipe, audio4, lyrics=[("early", -1.0, 1.0)])
    with pytest.raises(LyricsFormatError, match="line 3") as info:
        run(pipe, audio4, lyrics="[00:00.50] hello\n[00:01.00] fine\n[0x:02.00] broken stamp\n")
    assert info.value.line == 3
    with pytest.raises(LyricsFormatError, match="line 2"):
        run(pipe, audio4, lyrics="[00:00.50] hello\nno stamp here\n")


def test_bad_arguments(pipe, audio4):
    with pytest.raises(ValueError, match="output_type"):
        run(pipe, audio4, output_type="mp4")
    with pytest.raises(ValueError, match="num_inference_steps"):
        run(pipe, audio4, num_inference_steps=0)
    with pytest.raises(ValueError, match="num_dances_per_prompt"):
        run(pipe, audio4, num_dances_per_prompt=0)
    with pytest.raises(ValueError, match=r"start=5\.0 s is outside the audio \(4\.00 s\)"):
        run(pipe, audio4, start=5.0)
    with pytest.raises(ValueError, match="outside the audio"):
        run(pipe, audio4, start=-1.0)
    with pytest.raises(ValueError, match="duration must be positive"):
        run(pipe, audio4, duration=0.0)
    with pytest.raises(ValueError, match="duration must be positive"):
        run(pipe, audio4, duration=float("nan"))
    with pytest.raises(ValueError, match="at least 1 s"):
        run(pipe, audio4, duration=0.5)
    with pytest.raises(ValueError, match="at least 1 s"):
        run(pipe, audio4, start=3.5)  # only 0.5 s left
    with pytest.raises(ValueError, match="callback tensor"):
        run(pipe, audio4, callback_on_step_end=lambda *a: {}, callback_on_step_end_tensor_inputs=["noise"])


# ----------------------------------------------------------------------------- callback


def test_callback_on_step_end(pipe, audio4, normalizers):
    calls = []

    def record(p, i, t, kw):
        assert p is pipe
        calls.append((i, int(t), tuple(kw["latents"].shape), tuple(kw["x0"].shape)))
        return {}

    run(
        pipe,
        audio4,
        num_inference_steps=4,
        num_dances_per_prompt=2,
        callback_on_step_end=record,
        callback_on_step_end_tensor_inputs=["latents", "x0"],
    )
    assert [c[0] for c in calls] == [0, 1, 2, 3]
    assert [c[1] for c in calls] == [int(t) for t in pipe.scheduler.timesteps]
    assert all(c[2] == (2, 120, 151) and c[3] == (2, 120, 151) for c in calls)

    def zero_last(p, i, t, kw):
        return {"latents": torch.zeros_like(kw["latents"])} if i == STEPS - 1 else kw

    out = run(pipe, audio4, callback_on_step_end=zero_last, output_type="features")
    expected = normalizers[0].denormalize(torch.zeros(151)).numpy()
    np.testing.assert_allclose(out.features[0], np.broadcast_to(expected, (120, 151)), atol=1e-6)


# ----------------------------------------------------------------------------- dtype


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_half_precision_pipeline(normalizers, audio4, dtype):
    fresh = [MotionNormalizer(n.config.dim).fit(torch.stack([n.data_min, n.data_max])) for n in normalizers]
    p = LMDPipeline(_tiny_denoiser(), make_scheduler("ddim"), *fresh)
    p.set_progress_bar_config(disable=True)
    # Beat snapping off: its re-timing is a discrete choice that a rounding difference can flip
    # (it did for bf16 on an AMD EPYC: 25 % of the largest feature, 1.05 % with snapping off;
    # fp16 0.12 %), and the denoiser is what half precision changes.
    ref = run(p, audio4, output_type="smpl", beat_snap=False)
    p.to(dtype)
    assert p.denoiser.dtype == dtype
    out = run(p, audio4, output_type="smpl", beat_snap=False)
    for name in ("poses", "trans", "joints", "features"):
        v = getattr(out, name)
        assert v.dtype == np.float32 and np.isfinite(v).all(), name
    # Same dance up to rounding (measured: 0.1 % of the largest feature in fp16, 0.8 % in bf16).
    assert np.abs(out.features - ref.features).max() < 0.05 * np.abs(ref.features).max()
    assert np.isfinite(run(p, audio4, output_type="features").features).all()  # snapping on, too


def test_no_warnings_on_a_clean_call(pipe, audio4):
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        run(pipe, audio4, output_type="features")


# ----------------------------------------------------------------------------- clear, early errors


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"guidance_scale": float("nan")}, r"guidance_scale must be a finite number, got nan"),
        ({"guidance_scale": float("inf")}, r"guidance_scale must be a finite number, got inf"),
        ({"lyrics_guidance_scale": float("nan")}, r"lyrics_guidance_scale must be a finite number"),
        ({"lyrics_guidance_scale": -float("inf")}, r"lyrics_guidance_scale must be a finite number"),
        ({"guidance_scale": "2"}, r"guidance_scale must be a number, got '2'"),
        ({"eta": float("nan")}, r"eta must be a finite number"),
        ({"eta": -1.0}, r"eta must be >= 0"),
        ({"start": float("nan")}, r"start must be a finite number of seconds"),
        ({"duration": float("inf")}, r"duration must be positive and finite"),
        ({"num_inference_steps": 2.5}, r"num_inference_steps must be a whole number"),
        ({"window_batch_size": 0}, r"window_batch_size must be >= 1"),
        ({"guidance_start": -0.1}, r"guidance_start must be >= 0"),
        ({"guidance_end": float("nan")}, r"guidance_end must be a finite number"),
        ({"guidance_start": 0.5, "guidance_end": 0.5}, r"0 <= guidance_start < guidance_end <= 1"),
        ({"guidance_end": 1.5}, r"0 <= guidance_start < guidance_end <= 1 .*got 0 and 1.5"),
        ({"lyrics_guidance_start": -0.1}, r"lyrics_guidance_start must be >= 0"),
        (
            {"guidance_start": 0.6, "lyrics_guidance_end": 0.5},
            r"0 <= lyrics_guidance_start < lyrics_guidance_end <= 1 .*got 0.6 and 0.5",
        ),
    ],
)
def test_every_number_is_checked_before_any_work(pipe, audio4, monkeypatch, kw, message):
    def no_work(*a, **k):
        raise AssertionError("the inputs were not checked first")

    monkeypatch.setattr(pipe, "prepare_audio", no_work)
    monkeypatch.setattr(pipe, "_denoise", no_work)
    with pytest.raises(ValueError, match=message):
        run(pipe, audio4, **kw)


def test_generators_must_match_the_number_of_dances(pipe, audio4):
    with pytest.raises(ValueError, match=r"generator is a list of 2 generators but num_dances_per_prompt=3"):
        pipe(
            audio4,
            LRC,
            sampling_rate=SR,
            num_inference_steps=2,
            num_dances_per_prompt=3,
            generator=[gen(0), gen(1)],
        )
    with pytest.raises(ValueError, match=r"list of 2 generators but num_dances_per_prompt=1"):
        pipe(audio4, LRC, sampling_rate=SR, num_inference_steps=2, generator=[gen(0), gen(1)])
    with pytest.raises(TypeError, match="generator must be a torch.Generator"):
        pipe(audio4, LRC, sampling_rate=SR, num_inference_steps=2, generator=0)
    two = pipe(
        audio4,
        LRC,
        sampling_rate=SR,
        num_inference_steps=2,
        num_dances_per_prompt=2,
        generator=[gen(0), gen(1)],
    )
    assert two.poses.shape[0] == 2


def test_lyrics_outside_the_excerpt_warn_with_where_they_are(pipe, tmp_path):
    from justlmd.pipelines._inputs import LMDWarning

    audio = song(6.0)
    late = "[00:04.00] wave your hand\n[00:05.00] clap along\n"
    with pytest.warns(LMDWarning) as rec:
        run(pipe, audio, lyrics=late, duration=2.0, num_inference_steps=2)
    msgs = [str(w.message) for w in rec]
    assert any(
        "none of the 2 lyric lines is sung in the excerpt 0.00-2.00 s (the lyrics are sung from 4.00 to 6.00 s)"
        in m
        for m in msgs
    ), msgs
    assert all(w.filename == __file__ for w in rec), [
        (w.filename, str(w.message)[:80]) for w in rec
    ]  # the caller's line, not torch's no_grad wrapper
    empty = tmp_path / "empty.lrc"
    empty.write_text("", encoding="utf-8")
    with pytest.warns(LMDWarning, match=r"empty\.lrc holds no lyric lines: the dance follows the music only"):
        run(pipe, audio, lyrics=str(empty), duration=2.0, num_inference_steps=2)
    with warnings.catch_warnings():  # lines inside the excerpt: no warning
        warnings.simplefilter("error", LMDWarning)
        run(pipe, audio, lyrics=late, start=3.5, duration=2.0, num_inference_steps=2)


def test_silent_audio_warning_says_what_the_dance_follows(pipe):
    from justlmd.pipelines._inputs import LMDWarning

    silent = np.zeros(4 * SR, np.float32)
    with pytest.warns(LMDWarning) as rec:
        run(pipe, silent, lyrics=None, num_inference_steps=2)
    (msg,) = [str(w.message) for w in rec]
    assert "silent" in msg and "no lyrics were given" in msg and "lyrics only" not in msg
    with pytest.warns(LMDWarning, match="the dance will follow the lyrics only"):
        run(pipe, silent, lyrics=LRC, num_inference_steps=2)


def test_devices_this_machine_lacks_are_clear_errors(pipe, saved_dir, monkeypatch):
    import justlmd.pipelines.pipeline_lmd as pl

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    loaded = []
    monkeypatch.setattr(pl.LMDPipeline, "from_pretrained", classmethod(lambda cls, *a, **k: loaded.append(a)))
    with pytest.raises(ValueError, match=r"device='cuda': .*(no CUDA support|no CUDA GPU).*use cpu"):
        load_pipeline(saved_dir, "cuda")
    with pytest.raises(ValueError, match=r"device='mps': Apple's Metal \(MPS\) backend is not available"):
        load_pipeline(saved_dir, "mps")
    with pytest.raises(ValueError, match=r"device='gpu0': not a device; use one of cpu, cuda, cuda:N, mps"):
        load_pipeline(saved_dir, "gpu0")
    with pytest.raises(ValueError, match=r"unsupported device type 'meta'"):
        load_pipeline(saved_dir, "meta")
    assert loaded == []  # refused before loading anything
    with pytest.raises(ValueError, match=r"device='cuda'"):
        pipe.to("cuda")


def test_float16_on_cpu_is_one_clear_warning(normalizers, capfd):
    from justlmd.pipelines._inputs import LMDWarning

    fresh = [MotionNormalizer(n.config.dim).fit(torch.stack([n.data_min, n.data_max])) for n in normalizers]
    p = LMDPipeline(_tiny_denoiser(), make_scheduler("ddim"), *fresh)
    capfd.readouterr()
    with pytest.warns(LMDWarning) as rec:
        p.to("cpu", torch.float16)
    assert [str(w.message).split(":")[0] for w in rec] == ["float16 on the CPU"]
    assert "runs" in str(rec[0].message) and rec[0].filename == __file__
    err = capfd.readouterr().err
    assert "cannot run with `cpu`" not in err and "should be kept in float32" not in err, err


def test_auto_threads_leave_the_busy_cores_to_their_owners_and_restore_torchs_setting():
    from justlmd.pipelines.threads import auto_num_threads, intra_op_threads

    assert auto_num_threads("cpu", cpus=2, busy=0.0) == 2
    assert auto_num_threads("cpu", cpus=2, busy=1.1) == 1
    assert auto_num_threads("cpu", cpus=2, busy=5.0) == 1  # never zero
    assert auto_num_threads("cpu", cpus=64, busy=0.0) == 8  # small ops gain nothing from more
    assert auto_num_threads("cuda", cpus=2, busy=0.0) is None  # the GPU's threads are torch's choice
    before = torch.get_num_threads()
    with intra_op_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
