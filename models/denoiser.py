"""The cross-modal motion denoiser: noisy motion + time step + music + timed lyrics -> clean motion.

Architecture (EDGE's FiLM transformer decoder, DESIGN.md §5, with lyrics added as a second
condition modality, and optional temporal patching):

* motion ``(B, T, 151)`` -> groups of ``p = patch_size`` frames -> Linear(p * 151 -> ``d_model``):
  one token per patch (``p = 1``: one per frame, as in EDGE). ``T`` need not be a multiple of
  ``p``: the last patch is padded internally (padded frames count as invalid) and the output is
  cropped back to ``T`` frames;
* time step -> sinusoidal embedding -> MLP -> ``d_model``;
* condition tokens, one per patch and modality: music ``(B, T, 35)`` -> Linear over the patch's
  concatenated frames, and frame-aligned lyric-line embeddings ``(B, T, lyrics_dim)`` -> Linear
  per frame, averaged over the patch; each plus a learned modality embedding, and frames where no
  lyric line is sung get a learned "no-lyric" vector instead. The concatenation ``[music; lyrics]``
  (``2 ceil(T / p)`` tokens) goes through ``num_cond_layers`` pre-norm encoder layers;
* ``num_layers`` pre-norm decoder layers: self-attention, cross-attention to the condition tokens
  and a GELU feed-forward block, the output of each FiLM-modulated (``x * (1 + scale) + shift``) by
  the time embedding plus the mean-pooled condition tokens;
* final LayerNorm -> Linear(``d_model`` -> p * 151) -> predicted clean motion x0 ``(B, T, 151)``.

Positions are rotary embeddings on queries and keys of every attention (self, cross and the
condition encoder), on one shared FRAME timeline: the token of patch ``k`` (motion, music and
lyrics alike) sits at frame ``p k + (p - 1) / 2``, its centre (``p = 1``: frame ``t`` at ``t``).
Attention therefore sees only frame offsets: the model works for any length ``T``, and temporal
alignment between dance and music/lyrics is a relative-position pattern that is easy to learn.

Why the condition tokens are patched too (and not kept one per frame): with ``p = 3`` and per-frame
condition tokens, every cross-attention still reads ``2T`` keys/values for ``T / 3`` queries. Measured
on the tiny preset (33 rows x 150 frames, 2 CPU threads, cached conditions), a step took 41.5 ms
with patched condition tokens vs 59.1 ms with per-frame ones (49.0 vs 83.0 ms without cached
cross-attention keys/values); ``tests/test_denoiser.py::test_forward_speed_report`` prints these
times for the shipped variant. Music keeps its frame resolution inside a token (frames are
concatenated, not averaged); only lyric-line changes are blurred by < p frames.

The conditions do not depend on x_t or t: :meth:`LMDDenoiser.encode_condition` runs the condition
branch once (encoder, pooled FiLM vector and, optionally, every cross-attention's keys/values) into a
:class:`ConditionCache` that ``forward(..., condition_cache=...)`` reuses at every diffusion step
(``justlmd.models.sampling.prepare_guidance`` does this for guided sampling).

Classifier-free guidance uses two separate learned null conditions: ``drop_music`` replaces a
sample's music tokens by a learned vector broadcast over time, ``drop_lyrics`` likewise for the
lyrics tokens (see ``justlmd.models.sampling.predict_x0`` for the guidance formula).

The FiLM projections and the output projection are zero-initialised: every FiLM starts as the
identity and the untrained model predicts x0 = 0 (the data mean in the normaliser's [-1, 1]
space), which keeps the first training steps stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin
from diffusers.utils import BaseOutput
from torch import nn

__all__ = ["ConditionCache", "LMDDenoiser", "LMDDenoiserOutput", "PRESETS"]

# Named sizes. Parameter counts (measured with ``LMDDenoiser.from_preset(name).num_parameters()``
# at the default motion_dim=151, music_dim=35, lyrics_dim=384) are listed in the docstring of
# ``LMDDenoiser.from_preset``.
PRESETS: dict[str, dict[str, Any]] = {
    # CPU-trainable (2.20 M parameters): the bundled LMD-Synth model. Patches of 3 frames (0.1 s) make
    # the decoder and condition encoder run on 3x fewer tokens: with cached conditions, 50 guided
    # DDIM steps over a 30 s song (11 windows x 3 rows) measured 2.9 s on 2 shared CPU cores
    # (patch 1, conditions encoded every step: 29.5 s).
    "tiny": dict(
        d_model=128, num_layers=4, num_heads=4, ff_dim=512, num_cond_layers=2, dropout=0.1, patch_size=3
    ),
    # EDGE's size (DESIGN.md §5): d=512, 8 layers, FF 1024, 8 heads, 2 condition layers, one token
    # per frame (45.05 M).
    "reference": dict(d_model=512, num_layers=8, num_heads=8, ff_dim=1024, num_cond_layers=2, dropout=0.1),
}


@dataclass
class LMDDenoiserOutput(BaseOutput):
    """Output of :class:`LMDDenoiser`.

    Attributes:
        sample: ``(B, T, motion_dim)`` predicted clean motion x0, in the normaliser's [-1, 1] space.
    """

    sample: torch.Tensor


# ----------------------------------------------------------------------------- building blocks


def _sinusoidal_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """``(B,)`` time steps (any real value) -> ``(B, dim)`` float32 sin/cos features (EDGE's recipe)."""
    half = dim // 2
    freqs = torch.exp(
        torch.arange(half, device=t.device, dtype=torch.float32) * (-math.log(10000.0) / max(half - 1, 1))
    )
    args = t.to(torch.float32)[:, None] * freqs[None, :]
    emb = torch.cat([args.sin(), args.cos()], dim=-1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


def _rotary(positions: torch.Tensor, head_dim: int, base: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``(L,)`` positions (frames) -> cos, sin ``(L, head_dim)`` in float32.

    Computed on the fly (not stored as a buffer) so that casting the model to fp16/bf16 does not
    round the frequencies.
    """
    inv_freq = 1.0 / base ** (
        torch.arange(0, head_dim, 2, device=positions.device, dtype=torch.float32) / head_dim
    )
    ang = positions.to(torch.float32)[:, None] * inv_freq[None, :]
    ang = torch.cat([ang, ang], dim=-1)
    return ang.cos(), ang.sin()


def _apply_rotary(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate ``x`` ``(B, H, L, Dh)`` by position (rotate-half convention)."""
    x1, x2 = x.chunk(2, dim=-1)
    rotated = torch.cat([-x2, x1], dim=-1)
    return (x.float() * cos + rotated.float() * sin).to(x.dtype)


class _Attention(nn.Module):
    """Multi-head attention with rotary queries/keys through ``scaled_dot_product_attention``."""

    def __init__(self, d_model: int, num_heads: int, dropout: float, rotary_base: float):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = d_model // num_heads
        self.rotary_base = rotary_base
        self.dropout = dropout
        self.to_q = nn.Linear(d_model, d_model)
        self.to_kv = nn.Linear(d_model, 2 * d_model)
        self.to_out = nn.Linear(d_model, d_model)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.view(b, n, self.num_heads, self.head_dim).transpose(1, 2)

    def project_kv(
        self, context: torch.Tensor, k_rot: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """context ``(B, Lk, d)`` -> rotated keys and values ``(B, H, Lk, Dh)``."""
        k, v = (self._heads(t) for t in self.to_kv(context).chunk(2, dim=-1))
        return _apply_rotary(k, *k_rot), v

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor,
        q_rot: tuple[torch.Tensor, torch.Tensor],
        k_rot: tuple[torch.Tensor, torch.Tensor],
        key_mask: torch.Tensor | None,
        kv: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """x ``(B, Lq, d)``, context ``(B, Lk, d)``, rotary tables ``(cos, sin)`` of
        :func:`_rotary` for ``(Lq,)``/``(Lk,)`` positions, key_mask ``(B, Lk)`` bool (True =
        attend; every row has at least one True) or None (attend everywhere); ``kv``: the
        :meth:`project_kv` of ``context`` when already computed (then ``context`` is not read)."""
        q = _apply_rotary(self._heads(self.to_q(x)), *q_rot)
        k, v = kv if kv is not None else self.project_kv(context, k_rot)
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=None if key_mask is None else key_mask[:, None, None, :],
            dropout_p=self.dropout if self.training else 0.0,
        )
        b, _, n, _ = out.shape
        return self.to_out(out.transpose(1, 2).reshape(b, n, -1))


class _FeedForward(nn.Module):
    def __init__(self, d_model: int, ff_dim: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(d_model, ff_dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff_dim, d_model)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class _FiLM(nn.Module):
    """``h * (1 + scale(c)) + shift(c)``; zero-initialised so it starts as the identity."""

    def __init__(self, d_model: int):
        super().__init__()
        self.proj = nn.Linear(d_model, 2 * d_model)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        scale, shift = self.proj(F.mish(c)).unsqueeze(1).chunk(2, dim=-1)
        return h * (1 + scale) + shift


class _CondEncoderLayer(nn.Module):
    """Pre-norm transformer encoder layer (rotary self-attention + GELU FF) over condition tokens."""

    def __init__(self, d_model: int, num_heads: int, ff_dim: int, dropout: float, rotary_base: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.attn = _Attention(d_model, num_heads, dropout, rotary_base)
        self.norm2 = nn.LayerNorm(d_model)
        self.ff = _FeedForward(d_model, ff_dim, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(
        self, x: torch.Tensor, rot: tuple[torch.Tensor, torch.Tensor], mask: torch.Tensor | None
    ) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.drop(self.attn(h, h, rot, rot, mask))
        return x + self.drop(self.ff(self.norm2(x)))


class _DecoderLayer(nn.Module):
    """EDGE's FiLM transformer decoder layer, pre-norm: self-attn, cross-attn, FF, each FiLM-modulated."""

    def __init__(self, d_model: int, num_heads: int, ff_dim: int, dropout: float, rotary_base: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.self_attn = _Attention(d_model, num_heads, dropout, rotary_base)
        self.film1 = _FiLM(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.cross_attn = _Attention(d_model, num_heads, dropout, rotary_base)
        self.film2 = _FiLM(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.ff = _FeedForward(d_model, ff_dim, dropout)
        self.film3 = _FiLM(d_model)
        self.drop = nn.Dropout(dropout)

    def forward(
        self,
        x: torch.Tensor,
        cond: torch.Tensor,
        film_c: torch.Tensor,
        x_rot: tuple[torch.Tensor, torch.Tensor],
        cond_rot: tuple[torch.Tensor, torch.Tensor],
        x_mask: torch.Tensor | None,
        cond_mask: torch.Tensor | None,
        cross_kv: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.drop(self.film1(self.self_attn(h, h, x_rot, x_rot, x_mask), film_c))
        h = self.norm2(x)
        x = x + self.drop(self.film2(self.cross_attn(h, cond, x_rot, cond_rot, cond_mask, cross_kv), film_c))
        return x + self.drop(self.film3(self.ff(self.norm3(x)), film_c))


# ----------------------------------------------------------------------------- the model


def _as_bool_rows(
    flag: torch.Tensor | bool | None, batch: int, device: torch.device, name: str
) -> torch.Tensor:
    if flag is None:
        return torch.zeros(batch, dtype=torch.bool, device=device)
    flag = torch.as_tensor(flag, device=device)
    if flag.ndim == 0:
        flag = flag.expand(batch)
    if flag.shape != (batch,):
        raise ValueError(
            f"{name} must be a bool or a (B,) = ({batch},) tensor, got shape {tuple(flag.shape)}"
        )
    return flag.to(torch.bool)


def _patch_positions(num_patches: int, patch_size: int, device: torch.device) -> torch.Tensor:
    """``(N,)`` float32 frame positions of patch centres: patch k covers frames ``[p k, p k + p)``."""
    return torch.arange(num_patches, device=device, dtype=torch.float32) * patch_size + (patch_size - 1) / 2


def _patch_mask(frame_mask: torch.Tensor, patch_size: int) -> torch.Tensor:
    """``(B, T)`` valid frames -> ``(B, ceil(T / p))`` valid patches (any frame valid)."""
    b, t = frame_mask.shape
    n = -(-t // patch_size)
    if patch_size == 1:
        return frame_mask
    return F.pad(frame_mask, (0, n * patch_size - t), value=False).view(b, n, patch_size).any(dim=-1)


@dataclass
class ConditionCache:
    """Everything a forward pass computes from the conditions alone (not from x_t or t).

    Built once per batch by :meth:`LMDDenoiser.encode_condition` and passed as
    ``forward(..., condition_cache=cache)`` at every diffusion step, so the condition encoder
    runs once per sampling run instead of once per step.

    Attributes:
        tokens: ``(B, L, d_model)`` condition tokens after the encoder layers and their final
            LayerNorm: the keys/values of every cross-attention. ``L = 2 N``, ``N = ceil(T / p)``:
            one music and one lyrics token per patch of ``p = patch_size`` frames,
            ``[music; lyrics]``.
        mask: ``(B, L)`` bool, True = the token may be attended to (its patch has a valid frame).
        positions: ``(L,)`` float32 frame position of each token on the 30 fps timeline (patch
            centres ``p k + (p - 1) / 2``).
        pooled: ``(B, d_model)`` ``pool_mlp`` of the masked token mean: the conditions' share of
            every FiLM modulation (added to the time embedding).
        frame_mask: ``(B, T)`` bool, True = valid motion frame (``padding_mask``; a sample with no
            valid frame counts as all valid, so attention stays finite).
        all_valid: every frame valid (no padding): attention then runs without a mask (decided
            once here, not with a device sync at every step).
        cross_kv: per decoder layer, the cross-attention's rotated keys and values
            ``(B, num_heads, L, head_dim)`` of ``tokens``, or None (each step projects them again).
    """

    tokens: torch.Tensor
    mask: torch.Tensor
    positions: torch.Tensor
    pooled: torch.Tensor
    frame_mask: torch.Tensor
    all_valid: bool
    cross_kv: list[tuple[torch.Tensor, torch.Tensor]] | None = None

    @property
    def batch_size(self) -> int:
        """B."""
        return int(self.tokens.shape[0])

    @property
    def num_frames(self) -> int:
        """T (frames, 30 fps)."""
        return int(self.frame_mask.shape[1])


class LMDDenoiser(ModelMixin, ConfigMixin):
    r"""Predicts clean motion x0 from noisy motion, the diffusion time step, music and timed lyrics.

    All inputs are frame-aligned at 30 fps on one timeline of ``T`` frames; ``T`` may be any
    length (rotary positions) and need not be a multiple of ``patch_size``.

    Args:
        motion_dim: per-frame motion features (151: 4 contacts, 3 root, 24 x 6-D rotations).
        music_dim: per-frame music features (35 for ``edge35``, 41 for ``beat41``).
        lyrics_dim: lyric-line embedding size of the text encoder (384 for MiniLM, 512 CLIP, 768 BERT).
        d_model: transformer width.
        num_layers: decoder layers.
        num_heads: attention heads (``d_model / num_heads`` must be even, for rotary).
        ff_dim: hidden size of the feed-forward blocks.
        num_cond_layers: encoder layers over the condition tokens (0 allowed).
        dropout: dropout in attention, feed-forward and residual branches.
        rotary_base: rotary frequency base; wavelengths span 2*pi .. 2*pi*base frames.
        patch_size: motion frames per decoder token (1 = one token per frame, EDGE). With ``p > 1``
            the decoder runs on ``ceil(T / p)`` tokens: about ``p`` times less work per step.
        music_recipe: the music-feature recipe the model was trained on
            (``justlmd.lmd_dataset.core.music.MUSIC_RECIPES``); the pipeline computes exactly this recipe.
            Configs saved before recipes existed load as ``"edge35"``.
        distillation: None for a diffusion model (the teacher). For a few-step student distilled
            from one (``justlmd.pipelines.distillation``): ``{"method", "guidance_scale",
            "lyrics_guidance_scale", "num_inference_steps", "teacher"}`` and optionally ``"eta"``
            -- the guidance weights folded into its weights (one forward pass per step instead of
            up to three), the step count it was trained for and its DDIM eta. The pipeline reads
            it for its defaults.
    """

    _supports_gradient_checkpointing = True

    @register_to_config
    def __init__(
        self,
        motion_dim: int = 151,
        music_dim: int = 35,
        lyrics_dim: int = 384,
        d_model: int = 512,
        num_layers: int = 8,
        num_heads: int = 8,
        ff_dim: int = 1024,
        num_cond_layers: int = 2,
        dropout: float = 0.1,
        rotary_base: float = 10000.0,
        patch_size: int = 1,
        music_recipe: str = "edge35",
        distillation: dict | None = None,
    ):
        super().__init__()
        from justlmd.lmd_dataset.core.music import music_dim as recipe_dim

        if recipe_dim(music_recipe) != music_dim:
            raise ValueError(
                f"music_dim ({music_dim}) does not match music_recipe {music_recipe!r} "
                f"({recipe_dim(music_recipe)} features)"
            )
        if d_model % num_heads or (d_model // num_heads) % 2:
            raise ValueError(
                f"d_model ({d_model}) must be divisible by num_heads ({num_heads}) into an even head size "
                "(rotary embeddings rotate pairs of channels)"
            )
        for name, value in (
            ("motion_dim", motion_dim),
            ("music_dim", music_dim),
            ("lyrics_dim", lyrics_dim),
            ("num_layers", num_layers),
            ("ff_dim", ff_dim),
            ("patch_size", patch_size),
        ):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if num_cond_layers < 0:
            raise ValueError(f"num_cond_layers must be >= 0, got {num_cond_layers}")

        self.gradient_checkpointing = False
        d = d_model
        p = int(patch_size)
        # One token = p consecutive frames, concatenated frame-major: (p * motion_dim,).
        self.input_proj = nn.Linear(p * motion_dim, d)

        self.time_mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.Mish(), nn.Linear(4 * d, d))

        # Condition tokens are patched like the motion (see _condition_tokens).
        self.music_proj = nn.Linear(p * music_dim, d)
        self.lyrics_proj = nn.Linear(lyrics_dim, d)
        # Small random init (not zeros) so the two modalities and the null/no-lyric vectors are
        # distinguishable from the first step.
        self.music_embedding = nn.Parameter(torch.randn(d) * 0.02)
        self.lyrics_embedding = nn.Parameter(torch.randn(d) * 0.02)
        self.no_lyric_embedding = nn.Parameter(torch.randn(d) * 0.02)
        self.null_music = nn.Parameter(torch.randn(d) * 0.02)
        self.null_lyrics = nn.Parameter(torch.randn(d) * 0.02)

        self.cond_layers = nn.ModuleList(
            _CondEncoderLayer(d, num_heads, ff_dim, dropout, rotary_base) for _ in range(num_cond_layers)
        )
        self.cond_norm = nn.LayerNorm(d)
        self.pool_mlp = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))

        self.layers = nn.ModuleList(
            _DecoderLayer(d, num_heads, ff_dim, dropout, rotary_base) for _ in range(num_layers)
        )
        self.final_norm = nn.LayerNorm(d)
        self.output_proj = nn.Linear(d, p * motion_dim)
        nn.init.zeros_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> LMDDenoiser:
        """Build a randomly initialised model of a named size (``PRESETS``), with config overrides.

        Measured parameter counts (motion_dim=151, music_dim=35, lyrics_dim=384):
        ``tiny`` 2,196,677 (patch_size=3); ``reference`` 45,050,007.
        """
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})

    # ------------------------------------------------------------------ helpers

    def _check_input(self, x: torch.Tensor | None, name: str, b: int, t: int, dim: int) -> None:
        if x is None:
            return
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
        if x.shape != (b, t, dim):
            raise ValueError(
                f"{name} must have shape (B, T, {dim}) = ({b}, {t}, {dim}), got {tuple(x.shape)}"
            )

    def _rotary_tables(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.config
        return _rotary(positions, cfg.d_model // cfg.num_heads, cfg.rotary_base)

    def _frame_mask(self, padding_mask: torch.Tensor | None, b: int, t: int) -> torch.Tensor:
        device = self.input_proj.weight.device
        if padding_mask is None:
            return torch.ones(b, t, dtype=torch.bool, device=device)
        if not isinstance(padding_mask, torch.Tensor) or padding_mask.shape != (b, t):
            shape = (
                tuple(padding_mask.shape)
                if isinstance(padding_mask, torch.Tensor)
                else type(padding_mask).__name__
            )
            raise ValueError(f"padding_mask must have shape (B, T) = ({b}, {t}), got {shape}")
        valid = padding_mask.to(device=device, dtype=torch.bool)
        # A sample with no valid frame would give attention rows with nothing to attend to (NaN);
        # let it attend everywhere instead (its output is meaningless but finite).
        return valid | ~valid.any(dim=1, keepdim=True)

    def _condition_tokens(
        self,
        music: torch.Tensor | None,
        lyrics: torch.Tensor | None,
        lyrics_active: torch.Tensor | None,
        drop_music: torch.Tensor,
        drop_lyrics: torch.Tensor,
        valid: torch.Tensor,
        dtype: torch.dtype,
    ) -> torch.Tensor:
        """-> ``(B, 2N, d)`` tokens ``[music; lyrics]`` before the condition encoder, ``N = ceil(T / p)``.

        ``p = 1``: one token per frame. ``p > 1``: one token per patch of ``p`` frames, like the
        motion: music frames are concatenated (``music_proj`` is ``Linear(p * music_dim, d)``, so
        onsets keep their frame within the patch); lyric frames are projected one by one (with
        the no-lyric vector where no line is sung) and averaged over the patch's valid frames,
        because a lyric line spans seconds and a mean only blurs a line change by < p frames.
        Invalid frames are zeroed / left out, so their content never reaches a valid token.
        """
        d = self.config.d_model
        p = self.config.patch_size
        b, t = valid.shape
        n = -(-t // p)
        device = self.input_proj.weight.device

        def patches(z: torch.Tensor) -> torch.Tensor:
            """(B, T, C) -> (B, N, p, C), invalid and padded frames zero."""
            z = z.masked_fill(~valid[..., None], 0.0)
            if n * p != t:
                z = F.pad(z, (0, 0, 0, n * p - t))
            return z.reshape(b, n, p, z.shape[-1])

        null_m = self.null_music.to(dtype).expand(b, n, d)
        if music is None:
            m = null_m
        else:
            m = music.to(device=device, dtype=dtype)
            if p > 1:
                m = patches(m).reshape(b, n, p * m.shape[-1])
            m = self.music_proj(m) + self.music_embedding.to(dtype)
            m = torch.where(drop_music[:, None, None], null_m, m)

        null_l = self.null_lyrics.to(dtype).expand(b, n, d)
        if lyrics is None:
            lyr = null_l
        else:
            if lyrics_active is None:
                # Frames with no sung line carry all-zero embeddings (text_encoder.frame_embeddings).
                lyrics_active = lyrics.abs().amax(dim=-1) > 0
            elif not isinstance(lyrics_active, torch.Tensor) or lyrics_active.shape != (b, t):
                shape = (
                    tuple(lyrics_active.shape) if isinstance(lyrics_active, torch.Tensor) else lyrics_active
                )
                raise ValueError(f"lyrics_active must have shape (B, T) = ({b}, {t}), got {shape}")
            lyrics_active = lyrics_active.to(device=device, dtype=torch.bool)
            lyr = self.lyrics_proj(lyrics.to(device=device, dtype=dtype))
            lyr = torch.where(lyrics_active[..., None], lyr, self.no_lyric_embedding.to(dtype))
            if p > 1:
                count = patches(torch.ones_like(lyr[..., :1])).sum(dim=2).clamp(min=1.0)
                lyr = patches(lyr).sum(dim=2) / count
            lyr = lyr + self.lyrics_embedding.to(dtype)
            lyr = torch.where(drop_lyrics[:, None, None], null_l, lyr)
        return torch.cat([m, lyr], dim=1)

    # ------------------------------------------------------------------ conditions

    def encode_condition(
        self,
        music: torch.Tensor | None = None,
        lyrics: torch.Tensor | None = None,
        lyrics_active: torch.Tensor | None = None,
        padding_mask: torch.Tensor | None = None,
        drop_music: torch.Tensor | bool | None = None,
        drop_lyrics: torch.Tensor | bool | None = None,
        batch_size: int | None = None,
        num_frames: int | None = None,
        *,
        precompute_kv: bool = True,
    ) -> ConditionCache:
        """Encode the conditions of a batch once, for reuse at every diffusion step.

        Arguments as in :meth:`forward` (all frame-aligned, ``(B, T, ...)``). ``batch_size`` and
        ``num_frames`` give ``B`` and ``T`` when no condition tensor does (everything dropped /
        None); when given with tensors they must agree with them.

        ``precompute_kv`` also stores every decoder layer's cross-attention keys/values (they
        depend on the conditions only), which saved a further ~15 % of a cached step of the tiny
        model (33 x 150 frames, 2 CPU threads) at ``2 * num_layers * 2 ceil(T / p) * d_model``
        extra values per row: 0.4 MB (tiny, fp32, T = 150), 9.8 MB (reference). Turn it off
        to hold only the tokens (``2 ceil(T / p) * d_model`` values per row) when caching very
        many rows at once.

        Returns:
            a :class:`ConditionCache` for ``forward(sample (B, T, motion_dim), t,
            condition_cache=cache)``; results equal those of passing the conditions directly.
        """
        cfg = self.config
        if lyrics_active is not None and lyrics is None:
            lyrics_active = None  # nothing to mark active: lyrics are dropped
        shaped = [x for x in (music, lyrics, padding_mask) if isinstance(x, torch.Tensor) and x.ndim >= 2]
        b = int(batch_size) if batch_size is not None else (int(shaped[0].shape[0]) if shaped else None)
        t = int(num_frames) if num_frames is not None else (int(shaped[0].shape[1]) if shaped else None)
        if b is None or t is None:
            raise ValueError(
                "encode_condition needs batch_size and num_frames when no condition tensor "
                "(music, lyrics, padding_mask) gives B and T"
            )
        if b < 1 or t < 1:
            raise ValueError(f"encode_condition needs B >= 1 and T >= 1 frames, got B={b}, T={t}")
        self._check_input(music, "music", b, t, cfg.music_dim)
        self._check_input(lyrics, "lyrics", b, t, cfg.lyrics_dim)
        dtype = self.input_proj.weight.dtype
        device = self.input_proj.weight.device
        valid = self._frame_mask(padding_mask, b, t)
        drop_m = _as_bool_rows(drop_music, b, device, "drop_music")
        drop_l = _as_bool_rows(drop_lyrics, b, device, "drop_lyrics")

        pos = _patch_positions(-(-t // cfg.patch_size), cfg.patch_size, device)
        positions = torch.cat([pos, pos])
        patch_valid = _patch_mask(valid, cfg.patch_size)
        mask = torch.cat([patch_valid, patch_valid], dim=1)
        tokens = self._condition_tokens(music, lyrics, lyrics_active, drop_m, drop_l, valid, dtype)
        all_valid = bool(valid.all())
        if len(self.cond_layers):
            rot = self._rotary_tables(positions)
            attn_mask = None if all_valid else mask
            for layer in self.cond_layers:
                tokens = layer(tokens, rot, attn_mask)
        tokens = self.cond_norm(tokens)
        weights = mask.to(dtype)[..., None]
        pooled = self.pool_mlp((tokens * weights).sum(dim=1) / weights.sum(dim=1))
        cross_kv = None
        if precompute_kv:
            rot = self._rotary_tables(positions)
            cross_kv = []
            for layer in self.layers:
                k, v = layer.cross_attn.project_kv(tokens, rot)
                cross_kv.append((k, v.contiguous()))  # contiguous: do not keep the key half alive
        return ConditionCache(
            tokens=tokens,
            mask=mask,
            positions=positions,
            pooled=pooled,
            frame_mask=valid,
            all_valid=all_valid,
            cross_kv=cross_kv,
        )

    def _check_cache(self, cache: ConditionCache, b: int, t: int, padding_mask: torch.Tensor | None) -> None:
        if not isinstance(cache, ConditionCache):
            raise ValueError(f"condition_cache must be a ConditionCache, got {type(cache).__name__}")
        if (cache.batch_size, cache.num_frames) != (b, t):
            raise ValueError(
                f"condition_cache was encoded for (B, T) = ({cache.batch_size}, {cache.num_frames}) "
                f"but sample is ({b}, {t})"
            )
        weight = self.input_proj.weight
        if cache.tokens.dtype != weight.dtype or cache.tokens.device != weight.device:
            raise ValueError(
                f"condition_cache holds {cache.tokens.dtype} on {cache.tokens.device} but the model is "
                f"{weight.dtype} on {weight.device}: encode the conditions again after moving/casting the model"
            )
        if padding_mask is not None and not torch.equal(
            self._frame_mask(padding_mask, b, t), cache.frame_mask
        ):
            raise ValueError("padding_mask differs from the one condition_cache was encoded with")

    # ------------------------------------------------------------------ forward

    def forward(
        self,
        sample: torch.Tensor,
        timestep: torch.Tensor | float | int,
        music: torch.Tensor | None = None,
        lyrics: torch.Tensor | None = None,
        lyrics_active: torch.Tensor | None = None,
        padding_mask: torch.Tensor | None = None,
        drop_music: torch.Tensor | bool | None = None,
        drop_lyrics: torch.Tensor | bool | None = None,
        return_dict: bool = True,
        condition_cache: ConditionCache | None = None,
    ) -> LMDDenoiserOutput | tuple[torch.Tensor]:
        """Predict clean motion.

        Args:
            sample: ``(B, T, motion_dim)`` noisy motion x_t (variance-preserving scale, i.e. the
                output of a scheduler's ``scale_model_input``), normalised features.
            timestep: ``(B,)`` or scalar diffusion time step in ``[0, num_train_timesteps)``; may be
                fractional (Euler schedulers).
            music: ``(B, T, music_dim)`` music features, or None (= music dropped for every sample).
            lyrics: ``(B, T, lyrics_dim)`` embedding of the lyric line sung at each frame, zeros where
                none; or None (= lyrics dropped for every sample, i.e. music-only generation).
            lyrics_active: ``(B, T)`` bool, True where a lyric line is active; None = where ``lyrics``
                is non-zero.
            padding_mask: ``(B, T)`` bool, True = valid frame; padded frames neither attend nor are
                attended to and do not enter the pooled condition (with ``patch_size > 1`` a patch
                is valid if any of its frames is; padded frames inside it are zeroed first, so
                their content never matters). None = all valid.
            drop_music: ``(B,)`` bool (or one bool); True replaces that sample's music tokens by the
                learned null music condition.
            drop_lyrics: ``(B,)`` bool (or one bool); likewise for lyrics.
            return_dict: return :class:`LMDDenoiserOutput` (True) or a 1-tuple.
            condition_cache: the output of :meth:`encode_condition` for this batch; when given,
                the conditions are not encoded again and music, lyrics, lyrics_active, drop_music
                and drop_lyrics must be None (padding_mask may be None or the same mask).

        Returns:
            ``(B, T, motion_dim)`` predicted x0 in the model's dtype (output frames that were
            padding are arbitrary).
        """
        cfg = self.config
        if not isinstance(sample, torch.Tensor) or sample.ndim != 3 or sample.shape[-1] != cfg.motion_dim:
            shape = tuple(sample.shape) if isinstance(sample, torch.Tensor) else type(sample).__name__
            raise ValueError(f"sample must be a (B, T, {cfg.motion_dim}) tensor, got {shape}")
        b, t, _ = sample.shape
        if t < 1:
            raise ValueError("sample has no frames (T = 0)")
        if condition_cache is None:
            cache = self.encode_condition(
                music,
                lyrics,
                lyrics_active,
                padding_mask,
                drop_music,
                drop_lyrics,
                batch_size=b,
                num_frames=t,
                precompute_kv=False,
            )
        else:
            given = [
                name
                for name, x in (
                    ("music", music),
                    ("lyrics", lyrics),
                    ("lyrics_active", lyrics_active),
                    ("drop_music", drop_music),
                    ("drop_lyrics", drop_lyrics),
                )
                if x is not None
            ]
            if given:
                raise ValueError(
                    f"pass either condition_cache or the conditions, not both (got {', '.join(given)}): "
                    "the cache already holds the encoded conditions"
                )
            self._check_cache(condition_cache, b, t, padding_mask)
            cache = condition_cache
        dtype = self.input_proj.weight.dtype
        device = self.input_proj.weight.device

        timestep = torch.as_tensor(timestep, device=device)
        if timestep.ndim == 0:
            timestep = timestep.expand(b)
        if timestep.shape != (b,):
            raise ValueError(
                f"timestep must be a scalar or a (B,) = ({b},) tensor, got {tuple(timestep.shape)}"
            )
        film_c = self.time_mlp(_sinusoidal_embedding(timestep, cfg.d_model).to(dtype)) + cache.pooled

        # Temporal patching: frames [p k, p k + p) -> token k at the patch centre p k + (p - 1) / 2 of
        # the frame timeline the condition tokens use, so cross-attention sees true frame offsets.
        p = cfg.patch_size
        n = -(-t // p)
        x = sample.to(device=device, dtype=dtype)
        if p > 1:
            if not cache.all_valid:
                # Padded frames share a token with valid ones: zero them so their content cannot leak.
                x = x.masked_fill(~cache.frame_mask[..., None], 0.0)
            if n * p != t:
                x = F.pad(x, (0, 0, 0, n * p - t))
            x = x.reshape(b, n, p * cfg.motion_dim)
        valid = _patch_mask(cache.frame_mask, p)
        x_rot = self._rotary_tables(_patch_positions(n, p, device))
        cond_rot = self._rotary_tables(cache.positions)
        x_mask, cond_mask = (None, None) if cache.all_valid else (valid, cache.mask)

        x = self.input_proj(x)
        for i, layer in enumerate(self.layers):
            kv = cache.cross_kv[i] if cache.cross_kv is not None else None
            args = (x, cache.tokens, film_c, x_rot, cond_rot, x_mask, cond_mask, kv)
            if torch.is_grad_enabled() and self.gradient_checkpointing:
                x = self._gradient_checkpointing_func(layer, *args)
            else:
                x = layer(*args)
        out = self.output_proj(self.final_norm(x))
        if p > 1:
            out = out.reshape(b, n * p, cfg.motion_dim)[:, :t]
        if not return_dict:
            return (out,)
        return LMDDenoiserOutput(sample=out)
