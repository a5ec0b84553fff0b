"""The denoiser, schedulers, guided sampling and losses (``models/``), with tiny random models."""

from __future__ import annotations

import json
import math
import os
import statistics
import time

import pytest
import torch

from justlmd.models import (
    PRESETS,
    ConditionCache,
    Conditioning,
    GuidedCondition,
    LMDDenoiser,
    LMDDenoiserOutput,
    add_noise,
    diffusion_losses,
    make_scheduler,
    predict_x0,
    predict_x0_guided,
    prepare_guidance,
    sample,
)

torch.set_num_threads(1)

LYR = 16  # lyrics embedding size of the test models
SMALL = dict(d_model=32, num_layers=2, num_heads=2, ff_dim=64, num_cond_layers=1, lyrics_dim=LYR, dropout=0.0)


def _randomize(model: LMDDenoiser, seed: int = 0) -> LMDDenoiser:
    """Give the zero-initialised FiLM / output layers random weights, so outputs depend on inputs."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "film" in name or "output_proj" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.1)
    return model


def small_model(seed: int = 0, **kw) -> LMDDenoiser:
    torch.manual_seed(seed)
    return _randomize(LMDDenoiser(**{**SMALL, **kw}), seed).eval()


def inputs(b: int = 2, t: int = 40, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, t, 151, generator=g)
    music = torch.randn(b, t, 35, generator=g)
    lyrics = torch.randn(b, t, LYR, generator=g)
    active = torch.rand(b, t, generator=g) > 0.3
    lyrics = lyrics * active[..., None]
    ts = torch.randint(0, 1000, (b,), generator=g)
    return x, ts, music, lyrics, active


# ----------------------------------------------------------------------------- the denoiser


@pytest.mark.parametrize("t", [120, 150, 200])
def test_output_shape_any_length(t):
    model = small_model()
    x, ts, music, lyrics, active = inputs(2, t)
    with torch.no_grad():
        out = model(x, ts, music, lyrics, active)
    assert isinstance(out, LMDDenoiserOutput)
    assert out.sample.shape == (2, t, 151)
    assert torch.isfinite(out.sample).all()
    pad = torch.ones(2, t, dtype=torch.bool)
    pad[1, t // 2 :] = False
    with torch.no_grad():
        (y,) = model(x, ts, music, lyrics, active, padding_mask=pad, return_dict=False)
    assert y.shape == (2, t, 151) and torch.isfinite(y).all()


def test_fresh_model_predicts_zero_and_is_stable():
    # Zero-initialised output projection: x0 = 0 (the data mean in normalised space) at step 0.
    model = LMDDenoiser(**SMALL).eval()
    x, ts, music, lyrics, active = inputs()
    with torch.no_grad():
        assert model(x, ts, music, lyrics, active).sample.abs().max() == 0


@pytest.mark.parametrize("patch", [1, 2, 3])
def test_padding_does_not_affect_valid_frames(patch):
    # Padding ends mid-patch (31, 44, and a hole at 10..13): a valid patch then holds padded frames,
    # whose content must still not leak into the valid frames' outputs.
    model = small_model(patch_size=patch)
    x, ts, music, lyrics, active = inputs(2, 50)
    pad = torch.ones(2, 50, dtype=torch.bool)
    pad[0, 31:] = False
    pad[1, 44:] = False
    pad[1, 10:13] = False
    x2, music2, lyrics2, active2 = x.clone(), music.clone(), lyrics.clone(), active.clone()
    g = torch.Generator().manual_seed(7)
    x2[~pad] = torch.randn(int((~pad).sum()), 151, generator=g) * 5
    music2[~pad] = torch.randn(int((~pad).sum()), 35, generator=g) * 5
    lyrics2[~pad] = torch.randn(int((~pad).sum()), LYR, generator=g) * 5
    active2[~pad] = ~active2[~pad]
    with torch.no_grad():
        a = model(x, ts, music, lyrics, active, padding_mask=pad).sample
        b = model(x2, ts, music2, lyrics2, active2, padding_mask=pad).sample
        c = model(x, ts, music, lyrics, active).sample  # no mask: padded frames do matter
    torch.testing.assert_close(a[pad], b[pad], atol=1e-5, rtol=1e-5)
    assert (a[pad] - c[pad]).abs().max() > 1e-4


def test_fully_padded_sample_is_finite():
    model = small_model()
    x, ts, music, lyrics, active = inputs(2, 20)
    pad = torch.ones(2, 20, dtype=torch.bool)
    pad[1] = False
    with torch.no_grad():
        y = model(x, ts, music, lyrics, active, padding_mask=pad).sample
    assert torch.isfinite(y).all()


def test_drop_flags_and_null_conditions():
    model = small_model()
    x, ts, music, lyrics, active = inputs(2, 30)
    g = torch.Generator().manual_seed(3)
    other_music = torch.randn(music.shape, generator=g)
    other_lyrics = torch.randn(lyrics.shape, generator=g)
    yes = torch.ones(2, dtype=torch.bool)
    no = torch.zeros(2, dtype=torch.bool)
    with torch.no_grad():

        def f(m, ly, act, dm, dl):
            return model(x, ts, m, ly, act, drop_music=dm, drop_lyrics=dl).sample

        full = f(music, lyrics, active, no, no)
        # Each flag changes the output.
        assert (f(music, lyrics, active, yes, no) - full).abs().max() > 1e-4
        assert (f(music, lyrics, active, no, yes) - full).abs().max() > 1e-4
        # Without the flag, the inputs matter ...
        assert (f(other_music, lyrics, active, no, no) - full).abs().max() > 1e-4
        assert (f(music, other_lyrics, None, no, no) - full).abs().max() > 1e-4
        # ... with it, that modality's input is ignored, and None means "dropped".
        torch.testing.assert_close(f(music, lyrics, active, yes, no), f(other_music, lyrics, active, yes, no))
        torch.testing.assert_close(f(music, lyrics, active, yes, no), f(None, lyrics, active, no, no))
        torch.testing.assert_close(f(music, lyrics, active, no, yes), f(music, other_lyrics, None, no, yes))
        torch.testing.assert_close(f(music, lyrics, active, no, yes), f(music, None, None, no, no))
        # Per-sample flags: only sample 0 dropped.
        mixed = f(music, lyrics, active, torch.tensor([True, False]), no)
        torch.testing.assert_close(mixed[1], full[1])
        assert (mixed[0] - full[0]).abs().max() > 1e-4


def test_inactive_lyric_frames_ignore_their_embedding():
    model = small_model()
    x, ts, music, lyrics, active = inputs(1, 30)
    lyrics2 = lyrics.clone()
    lyrics2[~active] = 3.0  # content under inactive frames is replaced by the no-lyric vector
    with torch.no_grad():
        a = model(x, ts, music, lyrics, active).sample
        b = model(x, ts, music, lyrics2, active).sample
    torch.testing.assert_close(a, b)


def test_bad_inputs_raise_clear_errors():
    model = small_model()
    x, ts, music, lyrics, active = inputs(2, 20)
    with pytest.raises(ValueError, match="sample"):
        model(x[..., :150], ts)
    with pytest.raises(ValueError, match="music"):
        model(x, ts, music[:, :10])
    with pytest.raises(ValueError, match=rf"lyrics must have shape \(B, T, {LYR}\)"):
        model(x, ts, music, torch.zeros(2, 20, LYR + 1))
    with pytest.raises(ValueError, match="padding_mask"):
        model(x, ts, music, padding_mask=torch.ones(2, 19, dtype=torch.bool))
    with pytest.raises(ValueError, match="drop_music"):
        model(x, ts, music, drop_music=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="timestep"):
        model(x, torch.zeros(3), music)
    with pytest.raises(ValueError, match="even head size"):
        LMDDenoiser(d_model=30, num_heads=2)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_half_precision_forward(dtype):
    model = small_model().to(dtype)
    x, ts, music, lyrics, active = inputs(2, 24)
    pad = torch.ones(2, 24, dtype=torch.bool)
    pad[0, 20:] = False
    with torch.no_grad():
        y = model(x, ts, music, lyrics, active, padding_mask=pad).sample  # float32 inputs are cast
        ref = model.float()(x, ts, music, lyrics, active, padding_mask=pad).sample
    assert y.dtype == dtype and torch.isfinite(y).all()
    assert (y.float() - ref).abs().max() < 0.1 * ref.abs().max() + 0.05


def test_preset_parameter_counts():
    counts = {}
    for name in ("tiny", "reference"):
        with torch.device("meta"):
            counts[name] = sum(p.numel() for p in LMDDenoiser.from_preset(name).parameters())
    assert 1_000_000 <= counts["tiny"] <= 3_000_000, counts
    assert 40_000_000 <= counts["reference"] <= 60_000_000, counts
    assert PRESETS["reference"]["d_model"] == 512 and PRESETS["reference"]["num_layers"] == 8
    assert PRESETS["tiny"]["patch_size"] == 3 and PRESETS["reference"].get("patch_size", 1) == 1
    with pytest.raises(ValueError, match="unknown preset"):
        LMDDenoiser.from_preset("huge")


def test_save_load_round_trip(tmp_path):
    model = small_model()
    model.save_pretrained(tmp_path / "den")
    assert (tmp_path / "den" / "diffusion_pytorch_model.safetensors").is_file()
    loaded = LMDDenoiser.from_pretrained(tmp_path / "den").eval()
    assert loaded.config.d_model == 32 and loaded.config.lyrics_dim == LYR
    x, ts, music, lyrics, active = inputs()
    with torch.no_grad():
        torch.testing.assert_close(
            model(x, ts, music, lyrics, active).sample,
            loaded(x, ts, music, lyrics, active).sample,
            rtol=0,
            atol=0,
        )


def test_gradient_checkpointing_matches():
    model = small_model()
    model.train()
    x, ts, music, lyrics, active = inputs()
    ref = model(x, ts, music, lyrics, active).sample.square().mean()
    ref.backward()
    g_ref = model.input_proj.weight.grad.clone()
    model.zero_grad()
    model.enable_gradient_checkpointing()
    out = model(x, ts, music, lyrics, active).sample.square().mean()
    out.backward()
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(model.input_proj.weight.grad, g_ref, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------- temporal patching


@pytest.mark.parametrize("patch", [1, 2, 3])
@pytest.mark.parametrize("t", [150, 151, 200])
def test_patched_shapes_any_length(patch, t):
    model = small_model(patch_size=patch)
    assert model.input_proj.in_features == patch * 151 and model.output_proj.out_features == patch * 151
    x, ts, music, lyrics, active = inputs(2, t)
    pad = torch.ones(2, t, dtype=torch.bool)
    pad[1, t // 2 + 1 :] = False
    with torch.no_grad():
        y = model(x, ts, music, lyrics, active).sample
        y_pad = model(x, ts, music, lyrics, active, padding_mask=pad).sample
        cache = model.encode_condition(music, lyrics, active, pad)
    n = -(-t // patch)
    assert y.shape == y_pad.shape == (2, t, 151)
    assert torch.isfinite(y).all() and torch.isfinite(y_pad).all()
    assert cache.tokens.shape == (2, 2 * n, SMALL["d_model"]) and cache.mask.shape == (2, 2 * n)
    assert cache.frame_mask.shape == (2, t)
    # A patch is valid if any of its frames is.
    valid_patches = [n, -(-(t // 2 + 1) // patch)]
    assert cache.mask[:, :n].sum(dim=1).tolist() == valid_patches


@pytest.mark.parametrize(
    "patch, expected",
    [(1, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), (2, [0.5, 2.5, 4.5, 6.5]), (3, [1.0, 4.0, 7.0])],
)
def test_patch_positions_share_the_frame_timeline(patch, expected, monkeypatch):
    # Patch k of p frames sits at its centre frame p k + (p - 1) / 2, for motion and condition tokens.
    model = small_model(patch_size=patch)
    x, ts, music, lyrics, active = inputs(1, 7)
    cache = model.encode_condition(music, lyrics, active)
    assert cache.positions.dtype == torch.float32
    assert cache.positions.tolist() == expected * 2
    # The decoder's motion tokens use the same positions (recorded at the rotary tables).
    seen: list[list[float]] = []
    inner = model._rotary_tables

    def record(pos):
        seen.append(pos.tolist())
        return inner(pos)

    monkeypatch.setattr(model, "_rotary_tables", record)
    with torch.no_grad():
        model(x, ts, condition_cache=cache)
    assert seen == [expected, expected * 2]


@pytest.mark.parametrize("patch", [2, 3])
def test_internal_padding_equals_explicit_padding(patch):
    # T = 151 is padded internally to a multiple of p; padding it ourselves (and masking the padded
    # frames) must give the same valid frames, and the same as a batch with other padded content.
    model = small_model(patch_size=patch)
    x, ts, music, lyrics, active = inputs(2, 151)
    n = -(-151 // patch) * patch
    extra = n - 151
    g = torch.Generator().manual_seed(5)

    def padded(z):
        return torch.cat([z, torch.randn(z.shape[0], extra, *z.shape[2:], generator=g).to(z.dtype)], dim=1)

    pad = torch.ones(2, n, dtype=torch.bool)
    pad[:, 151:] = False
    with torch.no_grad():
        a = model(x, ts, music, lyrics, active).sample
        b = model(padded(x), ts, padded(music), padded(lyrics), padded(active), padding_mask=pad).sample
    torch.testing.assert_close(a, b[:, :151], atol=1e-5, rtol=1e-5)


def test_patched_model_fresh_zero_checkpointing_and_round_trip(tmp_path):
    model = LMDDenoiser(**SMALL, patch_size=3).eval()
    x, ts, music, lyrics, active = inputs(2, 40)
    with torch.no_grad():
        assert model(x, ts, music, lyrics, active).sample.abs().max() == 0
    model = small_model(patch_size=3)
    model.save_pretrained(tmp_path / "den")
    loaded = LMDDenoiser.from_pretrained(tmp_path / "den").eval()
    assert loaded.config.patch_size == 3
    with torch.no_grad():
        torch.testing.assert_close(
            model(x, ts, music, lyrics, active).sample,
            loaded(x, ts, music, lyrics, active).sample,
            rtol=0,
            atol=0,
        )
    model.train()
    ref = model(x, ts, music, lyrics, active).sample.square().mean()
    ref.backward()
    g_ref = model.input_proj.weight.grad.clone()
    model.zero_grad()
    model.enable_gradient_checkpointing()
    model(x, ts, music, lyrics, active).sample.square().mean().backward()
    torch.testing.assert_close(model.input_proj.weight.grad, g_ref, rtol=1e-4, atol=1e-6)


def test_configs_saved_before_patching_load_as_patch_1(tmp_path):
    model = small_model()
    model.save_pretrained(tmp_path / "old")
    cfg_path = tmp_path / "old" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    del cfg["patch_size"]  # what a checkpoint written before patch_size existed looks like
    cfg_path.write_text(json.dumps(cfg))
    loaded = LMDDenoiser.from_pretrained(tmp_path / "old").eval()
    assert loaded.config.patch_size == 1
    x, ts, music, lyrics, active = inputs()
    with torch.no_grad():
        torch.testing.assert_close(
            model(x, ts, music, lyrics, active).sample,
            loaded(x, ts, music, lyrics, active).sample,
            rtol=0,
            atol=0,
        )


def test_bad_patch_size_raises():
    for bad in (0, -2, 1.5):
        with pytest.raises(ValueError, match="patch_size"):
            LMDDenoiser(**{**SMALL, "patch_size": bad})


# ----------------------------------------------------------------------------- condition cache


@pytest.mark.parametrize("precompute_kv", [True, False])
@pytest.mark.parametrize("patch", [1, 3])
def test_cached_condition_equals_uncached(patch, precompute_kv):
    model = small_model(patch_size=patch)
    x, ts, music, lyrics, active = inputs(4, 37)
    pad = torch.ones(4, 37, dtype=torch.bool)
    pad[1, 20:] = False
    pad[3] = False  # fully padded row
    dm = torch.tensor([False, True, False, True])
    dl = torch.tensor([False, False, True, True])
    with torch.no_grad():
        cache = model.encode_condition(music, lyrics, active, pad, dm, dl, precompute_kv=precompute_kv)
        assert isinstance(cache, ConditionCache)
        assert (cache.batch_size, cache.num_frames) == (4, 37)
        n_tokens = 2 * -(-37 // patch)
        if precompute_kv:
            heads, d = SMALL["num_heads"], SMALL["d_model"]
            assert len(cache.cross_kv) == SMALL["num_layers"]
            assert all(k.shape == v.shape == (4, heads, n_tokens, d // heads) for k, v in cache.cross_kv)
        else:
            assert cache.cross_kv is None
        for seed in (0, 1):  # the same cache serves any x_t and t
            g = torch.Generator().manual_seed(seed)
            xs, tt = torch.randn(x.shape, generator=g), torch.randint(0, 1000, (4,), generator=g)
            ref = model(xs, tt, music, lyrics, active, padding_mask=pad, drop_music=dm, drop_lyrics=dl).sample
            got = model(xs, tt, condition_cache=cache).sample
            torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
            got = model(xs, tt, padding_mask=pad, condition_cache=cache, return_dict=False)[0]
            torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
        # No condition tensors at all: B and T come from the arguments.
        empty = model.encode_condition(batch_size=4, num_frames=37)
        torch.testing.assert_close(
            model(x, ts, condition_cache=empty).sample, model(x, ts).sample, atol=1e-6, rtol=0
        )


def test_condition_cache_misuse_raises():
    model = small_model(patch_size=3)
    x, ts, music, lyrics, active = inputs(2, 30)
    with torch.no_grad():
        cache = model.encode_condition(music, lyrics, active)
        with pytest.raises(ValueError, match="not both"):
            model(x, ts, music, condition_cache=cache)
        with pytest.raises(ValueError, match=r"encoded for \(B, T\) = \(2, 30\)"):
            model(x[:, :29], ts, condition_cache=cache)
        with pytest.raises(ValueError, match="padding_mask differs"):
            model(
                x,
                ts,
                padding_mask=torch.zeros(2, 30, dtype=torch.bool).index_fill_(1, torch.tensor([0]), True),
                condition_cache=cache,
            )
        with pytest.raises(ValueError, match="batch_size and num_frames"):
            model.encode_condition()
        with pytest.raises(ValueError, match="music"):
            model.encode_condition(music, batch_size=3)
        with pytest.raises(ValueError, match="encode the conditions again"):
            model.to(torch.float16)(x, ts, condition_cache=cache)


# ----------------------------------------------------------------------------- guidance


class _CountingModel(torch.nn.Module):
    def __init__(self, inner):
        super().__init__()
        self.inner = inner
        self.batches: list[int] = []

    def forward(self, sample, *args, **kw):
        self.batches.append(sample.shape[0])
        return self.inner(sample, *args, **kw)


def test_batched_guidance_matches_separate_passes():
    model = small_model()
    x, ts, music, lyrics, active = inputs(2, 30)
    pad = torch.ones(2, 30, dtype=torch.bool)
    pad[1, 25:] = False
    cond = Conditioning(music, lyrics, active, pad)
    yes = torch.ones(2, dtype=torch.bool)
    with torch.no_grad():
        full = model(x, ts, music, lyrics, active, pad).sample
        mus = model(x, ts, music, lyrics, active, pad, drop_lyrics=yes).sample
        unc = model(x, ts, music, lyrics, active, pad, drop_music=yes, drop_lyrics=yes).sample
    counting = _CountingModel(model)
    g, g_l = 2.0, 1.5
    got = predict_x0(counting, x, ts, cond, g, g_l)
    torch.testing.assert_close(got, unc + g * (full - unc) + g_l * (full - mus), atol=1e-5, rtol=1e-5)
    assert counting.batches == [6]  # three rows, one pass

    counting.batches.clear()
    torch.testing.assert_close(predict_x0(counting, x, ts, cond, 1.0, 0.0), full, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(predict_x0(counting, x, ts, cond, 0.0, 0.0), unc, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        predict_x0(counting, x, ts, cond, 2.0, 0.0), unc + 2 * (full - unc), atol=1e-5, rtol=1e-5
    )
    assert counting.batches == [2, 2, 4]
    # No lyrics: the full and music-only rows coincide and are evaluated once.
    counting.batches.clear()
    no_lyr = Conditioning(music, None, None, pad)
    with torch.no_grad():
        full_m = model(x, ts, music, padding_mask=pad).sample
    torch.testing.assert_close(
        predict_x0(counting, x, ts, no_lyr, 2.0, 3.0), unc + 2 * (full_m - unc), atol=1e-5, rtol=1e-5
    )
    assert counting.batches == [4]


class _CountingEncoder(_CountingModel):
    """Like _CountingModel, and exposes (and counts) the inner model's condition encoder."""

    def __init__(self, inner):
        super().__init__(inner)
        self.encodes: list[int] = []

    def encode_condition(self, *args, **kw):
        cache = self.inner.encode_condition(*args, **kw)
        self.encodes.append(cache.batch_size)
        return cache


@pytest.mark.parametrize("patch", [1, 3])
def test_prepare_guidance_then_predict_equals_predict_x0(patch):
    model = small_model(patch_size=patch)
    x, ts, music, lyrics, active = inputs(2, 31)
    pad = torch.ones(2, 31, dtype=torch.bool)
    pad[1, 22:] = False
    cond = Conditioning(music, lyrics, active, pad)
    for g, g_l, blocks in ((2.0, 1.5, 3), (1.0, 0.0, 1), (0.0, 0.0, 1), (2.0, 0.0, 2), (1.0, 2.0, 2)):
        counting = _CountingEncoder(model)
        guided = prepare_guidance(counting, cond, g, g_l)
        assert isinstance(guided, GuidedCondition) and guided.cache is not None
        assert guided.num_blocks == blocks and counting.encodes == [2 * blocks]
        for t in (999, ts):
            ref = predict_x0(model, x, t, cond, g, g_l)
            got = predict_x0_guided(counting, x, t, guided)
            torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
        assert counting.encodes == [2 * blocks] and counting.batches == [2 * blocks] * 2
    # No lyrics: full and music-only coincide (one block fewer); no tensors: B, T as arguments.
    guided = prepare_guidance(model, Conditioning(music, None, None, pad), 2.0, 3.0)
    assert guided.num_blocks == 2 and guided.rows["full"] == guided.rows["music"]
    torch.testing.assert_close(
        predict_x0_guided(model, x, ts, guided),
        predict_x0(model, x, ts, Conditioning(music, None, None, pad), 2.0, 3.0),
        atol=1e-6,
        rtol=0,
    )
    unc = prepare_guidance(model, Conditioning(), 2.0, 0.0, batch_size=2, num_frames=31)
    torch.testing.assert_close(
        predict_x0_guided(model, x, ts, unc), predict_x0(model, x, ts, Conditioning(), 2.0), atol=1e-6, rtol=0
    )
    with pytest.raises(ValueError, match="batch_size and num_frames"):
        prepare_guidance(model, Conditioning(), 2.0)
    with pytest.raises(ValueError, match="prepared for"):
        predict_x0_guided(model, x[:, :30], ts, guided)


def test_sample_encodes_conditions_once():
    model = small_model(patch_size=3)
    _, _, music, lyrics, active = inputs(2, 20)
    cond = Conditioning(music, lyrics, active)
    counting = _CountingEncoder(model)
    kw = dict(num_inference_steps=5, guidance_scale=2.0, lyrics_guidance_scale=0.5)
    out = sample(
        counting, make_scheduler("ddim"), (2, 20, 151), cond, generator=torch.Generator().manual_seed(0), **kw
    )
    assert counting.encodes == [6] and counting.batches == [6] * 5
    # The same run through a wrapper without encode_condition (conditions passed every step).
    plain = _CountingModel(model)
    ref = sample(
        plain, make_scheduler("ddim"), (2, 20, 151), cond, generator=torch.Generator().manual_seed(0), **kw
    )
    assert plain.batches == [6] * 5
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------- schedulers / sampling


@pytest.mark.parametrize("name", ["ddpm", "ddim", "dpmsolver", "unipc", "euler"])
def test_every_scheduler_samples(name):
    model = small_model()
    _, _, music, lyrics, active = inputs(2, 24)
    cond = Conditioning(music, lyrics, active, None)
    sched = make_scheduler(name)
    assert sched.config.prediction_type == "sample"
    assert sched.config.beta_schedule == "squaredcos_cap_v2"
    out = sample(
        model,
        sched,
        (2, 24, 151),
        cond,
        num_inference_steps=6,
        generator=torch.Generator().manual_seed(0),
        guidance_scale=2.0,
        lyrics_guidance_scale=0.5,
    )
    assert out.shape == (2, 24, 151) and out.dtype == torch.float32
    assert torch.isfinite(out).all()
    again = sample(
        model,
        sched,
        (2, 24, 151),
        cond,
        num_inference_steps=6,
        generator=torch.Generator().manual_seed(0),
        guidance_scale=2.0,
        lyrics_guidance_scale=0.5,
    )
    torch.testing.assert_close(out, again, rtol=0, atol=0)


class _Oracle(torch.nn.Module):
    """Always predicts the same x0: every x0-scheduler must then land exactly on it."""

    def __init__(self, x0):
        super().__init__()
        self.x0 = torch.nn.Parameter(x0.clone(), requires_grad=False)
        self.inputs: list[torch.Tensor] = []

    def forward(self, sample, timestep, **kw):
        self.inputs.append(sample.clone())
        return LMDDenoiserOutput(
            sample=self.x0.expand(sample.shape[0] // self.x0.shape[0], -1, -1, -1).reshape(sample.shape)
        )


@pytest.mark.parametrize("name", ["ddpm", "ddim", "dpmsolver", "unipc", "euler"])
def test_schedulers_consume_x0_predictions(name):
    g = torch.Generator().manual_seed(0)
    target = torch.randn(1, 16, 151, generator=g).clamp(-1, 1)
    oracle = _Oracle(target)
    sched = make_scheduler(name)
    out = sample(oracle, sched, (1, 16, 151), Conditioning(), num_inference_steps=8, generator=g)
    torch.testing.assert_close(out, target, atol=1e-3, rtol=1e-3)
    # The model always sees the variance-preserving sample (unit-scale at t = 999), even for
    # Euler, whose latents start at sigma_max ~ 2e4.
    first = oracle.inputs[0]
    assert 0.8 < float(first.std()) < 1.2, float(first.std())


def test_step_hook_and_callback():
    model = small_model()
    _, _, music, lyrics, active = inputs(1, 16)
    target = torch.full((1, 16, 151), 0.25)
    calls = []

    def hook(i, t, x0):
        calls.append(i)
        return target.clone()

    seen = []
    out = sample(
        model,
        make_scheduler("ddim"),
        (1, 16, 151),
        Conditioning(music, lyrics, active),
        num_inference_steps=5,
        generator=torch.Generator().manual_seed(0),
        step_hook=hook,
        callback=lambda i, t, x, x0: seen.append((i, x.shape)),
    )
    assert calls == [0, 1, 2, 3, 4] and [s[0] for s in seen] == calls
    torch.testing.assert_close(out, target, atol=1e-4, rtol=1e-4)


def test_scheduler_errors_and_add_noise():
    with pytest.raises(ValueError, match="unknown scheduler"):
        make_scheduler("heun")
    with pytest.raises(ValueError, match="prediction_type"):
        make_scheduler("ddim", prediction_type="epsilon")
    eps_sched = make_scheduler("ddim")
    eps_sched.register_to_config(prediction_type="epsilon")
    with pytest.raises(ValueError, match="prediction_type='sample'"):
        sample(small_model(), eps_sched, (1, 8, 151), Conditioning(), num_inference_steps=2)
    x0 = torch.randn(3, 10, 151)
    noise = torch.randn(3, 10, 151)
    t = torch.tensor([0, 500, 999])
    ddpm = make_scheduler("ddpm")
    torch.testing.assert_close(add_noise(ddpm, x0, noise, t), ddpm.add_noise(x0, noise, t))
    # Euler's own add_noise is variance-exploding; ours stays VP for every scheduler.
    torch.testing.assert_close(add_noise(make_scheduler("euler"), x0, noise, t), ddpm.add_noise(x0, noise, t))
    with pytest.raises(ValueError, match="timesteps"):
        add_noise(ddpm, x0, noise, torch.tensor([0, 1, 1000]))


# ----------------------------------------------------------------------------- losses


def _clip(t: int = 32, seed: int = 0) -> torch.Tensor:
    """Raw 151-d features of a smooth synthetic motion (swaying joints, drifting pelvis)."""
    from justlmd.lmd_dataset.core.motion import encode_motion

    g = torch.Generator().manual_seed(seed)
    phase = torch.rand(72, generator=g) * 2 * math.pi
    amp = torch.rand(72, generator=g) * 0.4
    time_ = torch.arange(t, dtype=torch.float32)[:, None] / 30.0
    poses = amp * torch.sin(2 * math.pi * 1.0 * time_ + phase)
    trans = torch.stack(
        [0.2 * torch.sin(time_[:, 0]), 0.9 + 0.02 * torch.sin(6 * time_[:, 0]), 0.1 * time_[:, 0]], -1
    )
    return encode_motion(poses, trans)


def _normalizer(features: torch.Tensor):
    from justlmd.lmd_dataset.normalizer import MotionNormalizer

    return MotionNormalizer().fit(features)


def test_losses_values_and_gradients():
    raw = torch.stack([_clip(32, 0), _clip(32, 1)])
    norm = _normalizer(raw)
    true = norm.normalize(raw)
    pred = (true + 0.1 * torch.randn_like(true)).requires_grad_(True)
    losses = diffusion_losses(pred, true, norm)
    assert set(losses) == {"simple", "velocity", "fk", "foot_skate", "total"}
    for v in losses.values():
        assert v.ndim == 0 and torch.isfinite(v)
    expected = (
        0.636 * losses["simple"]
        + 2.964 * losses["velocity"]
        + 0.646 * losses["fk"]
        + 10.942 * losses["foot_skate"]
    )
    torch.testing.assert_close(losses["total"], expected)
    torch.testing.assert_close(losses["simple"], (pred - true).square().mean())
    losses["total"].backward()
    assert pred.grad is not None and torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    # The FK term alone reaches the rotation and root channels.
    pred.grad = None
    diffusion_losses(pred, true, norm, weights={"simple": 0, "velocity": 0, "fk": 1, "foot_skate": 0})[
        "total"
    ].backward()
    assert pred.grad[..., 7:].abs().sum() > 0 and pred.grad[..., 4:7].abs().sum() > 0
    assert pred.grad[..., :4].abs().sum() == 0

    # Perfect prediction: the reconstruction terms vanish; foot skate keeps the ground truth's own
    # slip under its contact labels, below CONTACT_THRESHOLD (0.01 m/frame) squared.
    zero = diffusion_losses(true, true, norm)
    for k in ("simple", "velocity", "fk"):
        assert float(zero[k]) == pytest.approx(0.0, abs=1e-10)
    assert 0.0 <= float(zero["foot_skate"]) < 0.01**2


def test_foot_skate_uses_predicted_contacts():
    raw = _clip(32, 0)[None]
    norm = _normalizer(raw)
    true = norm.normalize(raw)
    # Sliding the prediction's pelvis moves every foot: skating wherever contact is predicted.
    moved_raw = raw.clone()
    moved_raw[..., 4] += torch.arange(32) * 0.05
    planted, floating = moved_raw.clone(), moved_raw.clone()
    planted[..., 0:4] = 1.0
    floating[..., 0:4] = 0.0
    l_planted = diffusion_losses(norm.normalize(planted), true, norm)["foot_skate"]
    l_floating = diffusion_losses(norm.normalize(floating), true, norm)["foot_skate"]
    assert float(l_floating) == 0.0
    assert float(l_planted) > 1e-4


def test_losses_respect_padding():
    raw = torch.stack([_clip(32, 0), _clip(32, 1)])
    norm = _normalizer(raw)
    true = norm.normalize(raw)
    pad = torch.ones(2, 32, dtype=torch.bool)
    pad[1, 20:] = False
    pred = true + 0.05 * torch.randn_like(true)
    garbage = pred.clone()
    garbage[~pad] = 50.0
    a = diffusion_losses(pred, true, norm, padding_mask=pad)
    b = diffusion_losses(garbage, true, norm, padding_mask=pad)
    for k in a:
        torch.testing.assert_close(a[k], b[k])
    with pytest.raises(ValueError, match="normalizer"):
        diffusion_losses(pred, true, None)
    only_simple = diffusion_losses(pred, true, None, weights={"fk": 0, "foot_skate": 0})
    assert float(only_simple["fk"]) == 0.0
    with pytest.raises(ValueError, match="unknown loss weight"):
        diffusion_losses(pred, true, norm, weights={"fkk": 1})


def test_sample_weights_scale_each_samples_share_of_every_loss_term():
    raw = torch.stack([_clip(32, 0), _clip(32, 1)])
    norm = _normalizer(raw)
    true = norm.normalize(raw)
    pred = true + 0.05 * torch.randn(true.shape, generator=torch.Generator().manual_seed(0))
    per_sample = [diffusion_losses(pred[i : i + 1], true[i : i + 1], norm) for i in range(2)]
    weighted = diffusion_losses(pred, true, norm, sample_weights=torch.tensor([3.0, 0.0]))
    for k in ("simple", "velocity", "fk", "foot_skate", "total"):
        # Equal-length samples: the batch mean with weights (3, 0) is 3/2 of sample 0's own mean.
        torch.testing.assert_close(weighted[k], 1.5 * per_sample[0][k])
    torch.testing.assert_close(
        diffusion_losses(pred, true, norm, sample_weights=torch.ones(2))["total"],
        diffusion_losses(pred, true, norm)["total"],
    )
    with pytest.raises(ValueError, match="sample_weights must be"):
        diffusion_losses(pred, true, norm, sample_weights=torch.ones(3))


def test_frame_weights_count_each_frames_error_that_many_times():
    raw = torch.stack([_clip(32, 0), _clip(32, 1)])
    norm = _normalizer(raw)
    true = norm.normalize(raw)
    pred = true + 0.05 * torch.randn(true.shape, generator=torch.Generator().manual_seed(0))
    ones = diffusion_losses(pred, true, norm, frame_weights=torch.ones(2, 32))
    plain = diffusion_losses(pred, true, norm)
    for k in plain:
        torch.testing.assert_close(ones[k], plain[k])
    # Weight 2 on sample 0 and 0 on sample 1 is sample weights (2, 0), term by term.
    fw = torch.zeros(2, 32)
    fw[0] = 2.0
    by_frame = diffusion_losses(pred, true, norm, frame_weights=fw)
    by_sample = diffusion_losses(pred, true, norm, sample_weights=torch.tensor([2.0, 0.0]))
    for k in plain:
        torch.testing.assert_close(by_frame[k], by_sample[k])
    # Error only on frame 10: weighting another frame changes nothing, weighting frame 10 scales it.
    only = true.clone()
    only[:, 10] += 0.3
    hit = torch.ones(2, 32)
    hit[:, 10] = 5.0
    miss = torch.ones(2, 32)
    miss[:, 20] = 5.0
    base = diffusion_losses(only, true, norm)["simple"]
    torch.testing.assert_close(diffusion_losses(only, true, norm, frame_weights=miss)["simple"], base)
    torch.testing.assert_close(diffusion_losses(only, true, norm, frame_weights=hit)["simple"], 5.0 * base)
    with pytest.raises(ValueError, match="frame_weights must be"):
        diffusion_losses(pred, true, norm, frame_weights=torch.ones(2, 31))
    with pytest.raises(ValueError, match="finite and >= 0"):
        diffusion_losses(pred, true, norm, frame_weights=-torch.ones(2, 32))
    # the trainer, which builds its weights itself, skips the value check (a host sync per step)
    # but not the shape check, and the weights still apply
    unchecked = diffusion_losses(only, true, norm, frame_weights=hit, check_weights=False)["simple"]
    torch.testing.assert_close(unchecked, 5.0 * base)
    with pytest.raises(ValueError, match="frame_weights must be"):
        diffusion_losses(pred, true, norm, frame_weights=torch.ones(2, 31), check_weights=False)


def test_min_snr_weights_cap_the_clean_steps_and_fade_the_noisiest():
    from justlmd.models.diffusion import min_snr_weights

    sched = make_scheduler("ddpm")
    every = min_snr_weights(sched, torch.arange(1000))
    assert float(every.mean()) == pytest.approx(1.0, abs=1e-5)
    # Capped (flat) where SNR > gamma, then falling with the SNR: never rising with the noise.
    assert torch.all(every[1:] <= every[:-1] + 1e-6)
    assert float(every[0]) == pytest.approx(float(every[50]))
    assert float(every[999]) < 0.01 * float(every[0])
    abar = sched.alphas_cumprod[700].item()
    snr = abar / (1 - abar)
    assert float(every[700] / every[0]) == pytest.approx(snr / 5.0, rel=1e-4)
    with pytest.raises(ValueError, match="gamma"):
        min_snr_weights(sched, torch.arange(3), gamma=0.0)


@pytest.mark.parametrize("patch", [1, 3])
def test_tiny_model_overfits_one_clip(patch):
    """~100 Adam steps on one clip (random time steps) cut the loss at fixed time steps well down.

    ``patch=3`` is the tiny preset's patching; 32 frames is not a multiple of 3, so the internal
    padding of the last patch is trained through as well.
    """
    torch.manual_seed(0)
    t_len = 32
    raw = _clip(t_len, 0)[None]
    norm = _normalizer(raw)
    x0 = norm.normalize(raw)
    g = torch.Generator().manual_seed(0)
    music = torch.randn(1, t_len, 35, generator=g)
    model = LMDDenoiser(**{**SMALL, "dropout": 0.0, "patch_size": patch})
    sched = make_scheduler("ddpm")
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.0)
    batch = 16

    eval_t = torch.linspace(0, 999, batch).long()
    eval_noise = torch.randn(batch, t_len, 151, generator=g)

    def eval_loss() -> float:
        model.eval()
        with torch.no_grad():
            x_t = add_noise(sched, x0.expand(batch, -1, -1), eval_noise, eval_t)
            pred = model(x_t, eval_t, music.expand(batch, -1, -1)).sample
            loss = diffusion_losses(pred, x0.expand(batch, -1, -1), norm)["total"]
        model.train()
        return float(loss)

    before = eval_loss()
    for _ in range(100):
        ts = torch.randint(0, 1000, (batch,), generator=g)
        x_t = add_noise(sched, x0.expand(batch, -1, -1), torch.randn(batch, t_len, 151, generator=g), ts)
        pred = model(x_t, ts, music.expand(batch, -1, -1)).sample
        loss = diffusion_losses(pred, x0.expand(batch, -1, -1), norm)["total"]
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    after = eval_loss()
    assert after < 0.3 * before, (before, after)  # how fast is for benchmarks/bench_train.py


def _median_ms(f, repeats: int = 5) -> float:
    f()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def _time_tiny(patch: int, x, ts, music, lyrics, active, dm, dl) -> str:
    torch.manual_seed(0)
    model = _randomize(LMDDenoiser.from_preset("tiny", patch_size=patch)).eval()
    cond = dict(music=music, lyrics=lyrics, lyrics_active=active, drop_music=dm, drop_lyrics=dl)
    with torch.no_grad():
        cache = model.encode_condition(**cond)
        tokens_only = model.encode_condition(**cond, precompute_kv=False)
        ref = model(x, ts, **cond).sample
        for c in (cache, tokens_only):
            torch.testing.assert_close(model(x, ts, condition_cache=c).sample, ref, atol=1e-6, rtol=0)
        uncached = _median_ms(lambda: model(x, ts, **cond))
        cached_tokens = _median_ms(lambda: model(x, ts, condition_cache=tokens_only))
        cached = _median_ms(lambda: model(x, ts, condition_cache=cache))
        encode = _median_ms(lambda: model.encode_condition(**cond))
    return (
        f"tiny patch_size={patch} ({model.num_parameters():,} params), 33x150 frames: "
        f"forward {uncached:.1f} ms with condition encoding, {cached_tokens:.1f} ms with cached tokens, "
        f"{cached:.1f} ms with cached tokens + cross K/V (encode once {encode:.1f} ms); "
        f"50 steps ~ {50 * uncached / 1e3:.2f} s vs {(50 * cached + encode) / 1e3:.2f} s"
    )


@pytest.mark.skipif(
    os.environ.get("JUSTLMD_BENCH") != "1", reason="timing report: set JUSTLMD_BENCH=1 (~1 min)"
)
def test_forward_speed_report(capsys):
    """Prints forward times of the tiny preset for one guided step of a 30 s song (11 windows of
    150 frames x 3 guidance rows = 33 rows), 2 threads, median of 5 after a warm-up. Times are
    printed, not asserted (the machine is shared); the cached outputs are checked."""
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        b, t = 33, 150
        g = torch.Generator().manual_seed(0)
        x = torch.randn(b, t, 151, generator=g)
        music = torch.randn(b, t, 35, generator=g)
        lyrics = torch.randn(b, t, 384, generator=g)
        active = torch.rand(b, t, generator=g) > 0.3
        dm = torch.arange(b) >= 22  # row blocks: full, music-only, unconditional
        dl = torch.arange(b) >= 11
        ts = torch.full((b,), 500)
        lines = [_time_tiny(patch, x, ts, music, lyrics, active, dm, dl) for patch in (1, 3)]
        with capsys.disabled():
            print("\n" + "\n".join(lines))
    finally:
        torch.set_num_threads(threads)


def test_swapping_the_sampler_keeps_the_noise_schedule_and_ddim_eta1_stays_finite():
    import numpy as np
    from diffusers import DDIMScheduler

    from justlmd.models.diffusion import scheduler_step, swap_sampler

    betas = np.linspace(1e-4, 0.02, 1000).tolist()
    trained = DDIMScheduler(
        num_train_timesteps=1000, trained_betas=betas, prediction_type="sample", clip_sample=False
    )
    for name in ("dpmsolver", "ddpm", "unipc", "euler", "ddim"):
        new = swap_sampler(trained, name)
        assert new.config.prediction_type == "sample"
        torch.testing.assert_close(new.betas, trained.betas)
    # The first DDIM step from pure noise with eta = 1 (sqrt of 1 - abar_prev - sigma^2 = 0).
    s = make_scheduler("ddim")
    s.set_timesteps(5)
    x = torch.randn(1, 8, 151, generator=torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    for t in s.timesteps:
        x = scheduler_step(s, torch.zeros_like(x), t, x, eta=1.0, generator=g)
        assert torch.isfinite(x).all()


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_ddim_ends_on_the_prediction_at_every_step_count(eta):
    """A denoiser that predicts x0 exactly gets x0 back, whatever the step count: diffusers' DDIM
    step lands the last step on time 0 for 6, 7, 11, ... of 1000 steps, which left that time's
    noise in the dance (a 1.5 m/s root jitter at 60 steps)."""
    from justlmd.models.diffusion import scheduler_step

    x0 = torch.randn(2, 12, 151, generator=torch.Generator().manual_seed(0))
    broken = []
    for n in (1, 4, 5, 6, 7, 8, 11, 13, 15, 50, 60, 80):
        s = make_scheduler("ddim")
        s.set_timesteps(n)
        x = torch.randn(x0.shape, generator=torch.Generator().manual_seed(1))
        g = torch.Generator().manual_seed(2)
        for t in s.timesteps:
            last = x
            x = scheduler_step(s, x0, t, x, eta=eta, generator=g)
        torch.testing.assert_close(x, x0, atol=1e-6, rtol=0, msg=f"{n} steps")
        own = s.step(
            x0, s.timesteps[-1], last, eta=eta, generator=torch.Generator().manual_seed(3)
        ).prev_sample
        if not torch.allclose(own, x0, atol=1e-4):
            broken.append(n)
    # The counts where diffusers' own step misses the end (the test would catch the bug there).
    assert broken == [6, 7, 11, 13, 15, 60]
    # Without set_alpha_to_one the chain ends at alphas_cumprod[0], where diffusers' step lands:
    # its numbers are kept exactly.
    s = make_scheduler("ddim", set_alpha_to_one=False)
    s.set_timesteps(6)
    x = torch.randn(x0.shape, generator=torch.Generator().manual_seed(1))
    t = s.timesteps[-1]
    ours = scheduler_step(s, x0, t, x, eta=eta, generator=torch.Generator().manual_seed(3))
    theirs = s.step(x0, t, x, eta=eta, generator=torch.Generator().manual_seed(3)).prev_sample
    torch.testing.assert_close(ours, theirs, atol=0, rtol=0)
