"""The cross-modal motion denoiser: noisy motion + time step + music + timed lyrics -> clean motion.

Architecture (EDGE's FiLM transformer decoder, DESIGN.md §5, with lyrics added as a second
condition modality):

* motion ``(B, T, 151)`` -> Linear -> ``d_model`` tokens, one per frame (30 fps);
* time step -> sinusoidal embedding -> MLP -> ``d_model``;
* condition tokens, one per frame and modality: music ``(B, T, 35)`` -> Linear and frame-aligned
  lyric-line embeddings ``(B, T, lyrics_dim)`` -> Linear, each plus a learned modality embedding;
  frames where no lyric line is sung get a learned "no-lyric" vector instead. The concatenation
  ``[music; lyrics]`` (2T tokens) goes through ``num_cond_layers`` pre-norm encoder layers;
* ``num_layers`` pre-norm decoder layers: self-attention, cross-attention to the condition tokens
  and a GELU feed-forward block, the output of each FiLM-modulated (``x * (1 + scale) + shift``) by
  the time embedding plus the mean-pooled condition tokens;
* final LayerNorm -> Linear -> predicted clean motion x0 ``(B, T, 151)``.

Positions are rotary embeddings on queries and keys of every attention (self, cross and the
condition encoder). Motion frame ``t``, music frame ``t`` and lyrics frame ``t`` all sit at
position ``t`` of one shared timeline, so attention sees only frame offsets: the model works for
any length ``T`` and temporal alignment between dance and music/lyrics is a relative-position
pattern that is easy to learn.

Classifier-free guidance uses two separate learned null conditions: ``drop_music`` replaces a
sample's music tokens by a learned vector broadcast over time, ``drop_lyrics`` likewise for the
lyrics tokens (see ``models.sampling.predict_x0`` for the guidance formula).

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

__all__ = ["LMDDenoiser", "LMDDenoiserOutput", "PRESETS"]

# Named sizes. Parameter counts (measured with ``LMDDenoiser.from_preset(name).num_parameters()``
# at the default motion_dim=151, music_dim=35, lyrics_dim=384) are listed in the docstring of
# ``LMDDenoiser.from_preset``.
PRESETS: dict[str, dict[str, Any]] = {
    # CPU-trainable (2.11 M parameters): the bundled LMD-Synth model.
    "tiny": dict(d_model=128, num_layers=4, num_heads=4, ff_dim=512, num_cond_layers=2, dropout=0.1),
    # EDGE's size (DESIGN.md §5): d=512, 8 layers, FF 1024, 8 heads, 2 condition layers (45.05 M).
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

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor,
        q_pos: torch.Tensor,
        k_pos: torch.Tensor,
        key_mask: torch.Tensor,
    ) -> torch.Tensor:
        """x ``(B, Lq, d)``, context ``(B, Lk, d)``, positions ``(Lq,)``/``(Lk,)``,
        key_mask ``(B, Lk)`` bool (True = attend; every row has at least one True)."""
        q = self._heads(self.to_q(x))
        k, v = (self._heads(t) for t in self.to_kv(context).chunk(2, dim=-1))
        cos_q, sin_q = _rotary(q_pos, self.head_dim, self.rotary_base)
        cos_k, sin_k = _rotary(k_pos, self.head_dim, self.rotary_base)
        q = _apply_rotary(q, cos_q, sin_q)
        k = _apply_rotary(k, cos_k, sin_k)
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=key_mask[:, None, None, :],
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

    def forward(self, x: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.drop(self.attn(h, h, pos, pos, mask))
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
        x_pos: torch.Tensor,
        cond_pos: torch.Tensor,
        x_mask: torch.Tensor,
        cond_mask: torch.Tensor,
    ) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.drop(self.film1(self.self_attn(h, h, x_pos, x_pos, x_mask), film_c))
        h = self.norm2(x)
        x = x + self.drop(self.film2(self.cross_attn(h, cond, x_pos, cond_pos, cond_mask), film_c))
        return x + self.drop(self.film3(self.ff(self.norm3(x)), film_c))


# ----------------------------------------------------------------------------- the model


def _as_bool_rows(flag: torch.Tensor | bool | None, batch: int, device: torch.device, name: str) -> torch.Tensor:
    if flag is None:
        return torch.zeros(batch, dtype=torch.bool, device=device)
    flag = torch.as_tensor(flag, device=device)
    if flag.ndim == 0:
        flag = flag.expand(batch)
    if flag.shape != (batch,):
        raise ValueError(f"{name} must be a bool or a (B,) = ({batch},) tensor, got shape {tuple(flag.shape)}")
    return flag.to(torch.bool)


class LMDDenoiser(ModelMixin, ConfigMixin):
    r"""Predicts clean motion x0 from noisy motion, the diffusion time step, music and timed lyrics.

    All inputs are frame-aligned at 30 fps on one timeline of ``T`` frames; ``T`` may be any
    length (rotary positions).

    Args:
        motion_dim: per-frame motion features (151: 4 contacts, 3 root, 24 x 6-D rotations).
        music_dim: per-frame music features (35, ``lmd_dataset.music``).
        lyrics_dim: lyric-line embedding size of the text encoder (384 for MiniLM, 512 CLIP, 768 BERT).
        d_model: transformer width.
        num_layers: decoder layers.
        num_heads: attention heads (``d_model / num_heads`` must be even, for rotary).
        ff_dim: hidden size of the feed-forward blocks.
        num_cond_layers: encoder layers over the condition tokens (0 allowed).
        dropout: dropout in attention, feed-forward and residual branches.
        rotary_base: rotary frequency base; wavelengths span 2*pi .. 2*pi*base frames.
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
    ):
        super().__init__()
        if d_model % num_heads or (d_model // num_heads) % 2:
            raise ValueError(
                f"d_model ({d_model}) must be divisible by num_heads ({num_heads}) into an even head size "
                "(rotary embeddings rotate pairs of channels)"
            )
        for name, value in (("motion_dim", motion_dim), ("music_dim", music_dim), ("lyrics_dim", lyrics_dim),
                            ("num_layers", num_layers), ("ff_dim", ff_dim)):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if num_cond_layers < 0:
            raise ValueError(f"num_cond_layers must be >= 0, got {num_cond_layers}")

        self.gradient_checkpointing = False
        d = d_model
        self.input_proj = nn.Linear(motion_dim, d)

        self.time_mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.Mish(), nn.Linear(4 * d, d))

        self.music_proj = nn.Linear(music_dim, d)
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
        self.output_proj = nn.Linear(d, motion_dim)
        nn.init.zeros_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> LMDDenoiser:
        """Build a randomly initialised model of a named size (``PRESETS``), with config overrides.

        Measured parameter counts (motion_dim=151, music_dim=35, lyrics_dim=384):
        ``tiny`` 2,110,103; ``reference`` 45,050,007.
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
            raise ValueError(f"{name} must have shape (B, T, {dim}) = ({b}, {t}, {dim}), got {tuple(x.shape)}")

    def _condition_tokens(
        self,
        music: torch.Tensor | None,
        lyrics: torch.Tensor | None,
        lyrics_active: torch.Tensor | None,
        drop_music: torch.Tensor,
        drop_lyrics: torch.Tensor,
        b: int,
        t: int,
        dtype: torch.dtype,
    ) -> torch.Tensor:
        """-> ``(B, 2T, d)`` tokens ``[music; lyrics]`` before the condition encoder."""
        d = self.config.d_model
        device = self.input_proj.weight.device
        null_m = self.null_music.to(dtype).expand(b, t, d)
        if music is None:
            m = null_m
        else:
            m = self.music_proj(music.to(device=device, dtype=dtype)) + self.music_embedding.to(dtype)
            m = torch.where(drop_music[:, None, None], null_m, m)

        null_l = self.null_lyrics.to(dtype).expand(b, t, d)
        if lyrics is None:
            lyr = null_l
        else:
            if lyrics_active is None:
                # Frames with no sung line carry all-zero embeddings (text_encoder.frame_embeddings).
                lyrics_active = lyrics.abs().amax(dim=-1) > 0
            elif lyrics_active.shape != (b, t):
                raise ValueError(
                    f"lyrics_active must have shape (B, T) = ({b}, {t}), got {tuple(lyrics_active.shape)}"
                )
            lyrics_active = lyrics_active.to(device=device, dtype=torch.bool)
            lyr = self.lyrics_proj(lyrics.to(device=device, dtype=dtype))
            lyr = torch.where(lyrics_active[..., None], lyr, self.no_lyric_embedding.to(dtype))
            lyr = lyr + self.lyrics_embedding.to(dtype)
            lyr = torch.where(drop_lyrics[:, None, None], null_l, lyr)
        return torch.cat([m, lyr], dim=1)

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
                attended to and do not enter the pooled condition. None = all valid.
            drop_music: ``(B,)`` bool (or one bool); True replaces that sample's music tokens by the
                learned null music condition.
            drop_lyrics: ``(B,)`` bool (or one bool); likewise for lyrics.
            return_dict: return :class:`LMDDenoiserOutput` (True) or a 1-tuple.

        Returns:
            ``(B, T, motion_dim)`` predicted x0 in the model's dtype.
        """
        cfg = self.config
        if not isinstance(sample, torch.Tensor) or sample.ndim != 3 or sample.shape[-1] != cfg.motion_dim:
            shape = tuple(sample.shape) if isinstance(sample, torch.Tensor) else type(sample).__name__
            raise ValueError(f"sample must be a (B, T, {cfg.motion_dim}) tensor, got {shape}")
        b, t, _ = sample.shape
        if t < 1:
            raise ValueError("sample has no frames (T = 0)")
        self._check_input(music, "music", b, t, cfg.music_dim)
        self._check_input(lyrics, "lyrics", b, t, cfg.lyrics_dim)
        if lyrics_active is not None and lyrics is None:
            lyrics_active = None  # nothing to mark active: lyrics are dropped
        dtype = self.input_proj.weight.dtype
        device = self.input_proj.weight.device

        timestep = torch.as_tensor(timestep, device=device)
        if timestep.ndim == 0:
            timestep = timestep.expand(b)
        if timestep.shape != (b,):
            raise ValueError(f"timestep must be a scalar or a (B,) = ({b},) tensor, got {tuple(timestep.shape)}")

        if padding_mask is None:
            valid = torch.ones(b, t, dtype=torch.bool, device=device)
        else:
            if padding_mask.shape != (b, t):
                raise ValueError(
                    f"padding_mask must have shape (B, T) = ({b}, {t}), got {tuple(padding_mask.shape)}"
                )
            valid = padding_mask.to(device=device, dtype=torch.bool)
        # A sample with no valid frame would give attention rows with nothing to attend to (NaN);
        # let it attend everywhere instead (its output is meaningless but finite).
        valid = valid | ~valid.any(dim=1, keepdim=True)
        drop_m = _as_bool_rows(drop_music, b, device, "drop_music")
        drop_l = _as_bool_rows(drop_lyrics, b, device, "drop_lyrics")

        pos = torch.arange(t, device=device)
        cond_pos = torch.cat([pos, pos])
        cond_mask = torch.cat([valid, valid], dim=1)

        # Condition tokens -> encoder -> pooled summary for FiLM.
        cond = self._condition_tokens(music, lyrics, lyrics_active, drop_m, drop_l, b, t, dtype)
        for layer in self.cond_layers:
            cond = layer(cond, cond_pos, cond_mask)
        cond = self.cond_norm(cond)
        weights = cond_mask.to(dtype)[..., None]
        pooled = (cond * weights).sum(dim=1) / weights.sum(dim=1)
        film_c = self.time_mlp(_sinusoidal_embedding(timestep, cfg.d_model).to(dtype)) + self.pool_mlp(pooled)

        x = self.input_proj(sample.to(device=device, dtype=dtype))
        for layer in self.layers:
            args = (x, cond, film_c, pos, cond_pos, valid, cond_mask)
            if torch.is_grad_enabled() and self.gradient_checkpointing:
                x = self._gradient_checkpointing_func(layer, *args)
            else:
                x = layer(*args)
        out = self.output_proj(self.final_norm(x))
        if not return_dict:
            return (out,)
        return LMDDenoiserOutput(sample=out)
