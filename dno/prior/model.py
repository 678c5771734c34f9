"""The denoiser: an MDM-like transformer that predicts the clean motion x0 from x_t.

Tokens: one per frame (input projection of the 263 normalised features, after a small temporal
convolution). The diffusion step and the optional content/style labels make one condition vector,
which reaches the transformer in one of two ways (`ModelConfig.conditioning`):
- "token" (MDM, and the shipped prior): a leading token the frames attend to;
- "adaln" (DiT's adaLN-Zero, Peebles & Xie 2023): every block's layer norms are scaled and shifted,
  and its residual branches gated, by linear maps of the condition, zero at initialisation so each
  block starts as the identity. Every frame sees the step directly in every layer; DiT found it
  clearly better than in-context tokens at the same compute.
Sinusoidal positional encoding, so any length up to `max_frames` works. Classifier-free dropout of
the labels lets the same model sample unconditionally (index 0 of each label table means "none").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from dno.motion.representation import FEATURE_DIM
from dno.prior.diffusion import ALPHA_BAR

OUTPUTS = ("v", "x0")
CONDITIONINGS = ("adaln", "token")


@dataclass(frozen=True)
class ModelConfig:
    feature_dim: int = FEATURE_DIM
    width: int = 192
    layers: int = 4
    heads: int = 4
    ff: int = 512
    dropout: float = 0.1
    max_frames: int = 196
    num_content: int = 0  # label vocabulary sizes, 0 = unconditional model
    num_style: int = 0
    cond_drop: float = 0.1  # classifier-free dropout probability of the labels during training
    # > 0: a studio label of its own (1 Bandai, 2 any other studio's takes; `Takes.studio`), dropped on its own
    # with studio_drop, and `default_studio` when a call gives none: the unconditional motion of one studio
    num_studio: int = 0
    studio_drop: float = 0.1
    default_studio: int = 0
    # How the network's output F becomes the x0 estimate. "x0" (the shipped prior): F is x0. "v":
    # x0 = sqrt(ab_t) x_t - sqrt(1 - ab_t) F (F is -v, Salimans & Ho 2022); its samples kept their
    # noise at this width (assets/MODEL_CARD.md).
    output: str = "x0"
    conditioning: str = "token"  # or "adaln": see the module docstring

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> ModelConfig:
        """A saved config; files from before a field have that field's old behaviour."""
        return ModelConfig(**{"output": "x0", "conditioning": "token", **d})


def sinusoid(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """positions (...,) float → (..., dim) sinusoidal embedding."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device) / half)
    angle = positions[..., None].float() * freq
    return torch.cat([angle.sin(), angle.cos()], dim=-1)


class AdaLNBlock(nn.Module):
    """A pre-norm transformer block whose norms and residual gates are set by the condition c."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff, d))
        self.drop = nn.Dropout(dropout)
        self.modulation = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.modulation.weight)
        nn.init.zeros_(self.modulation.bias)

    def forward(self, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """h (B, F, d) tokens, c (B, d) the activated condition."""
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(c)[:, None].chunk(6, dim=-1)
        y = self.norm1(h) * (1 + scale1) + shift1
        h = h + gate1 * self.drop(self.attn(y, y, y, need_weights=False)[0])
        y = self.norm2(h) * (1 + scale2) + shift2
        return h + gate2 * self.drop(self.mlp(y))


class Denoiser(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        if cfg.output not in OUTPUTS:
            raise ValueError(f"unknown output '{cfg.output}'; choose one of {OUTPUTS}")
        if cfg.conditioning not in CONDITIONINGS:
            raise ValueError(f"unknown conditioning '{cfg.conditioning}'; choose one of {CONDITIONINGS}")
        self.cfg = cfg
        d = cfg.width
        self.in_conv = nn.Conv1d(cfg.feature_dim, d, kernel_size=3, padding=1)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.content = nn.Embedding(cfg.num_content + 1, d) if cfg.num_content else None
        self.style = nn.Embedding(cfg.num_style + 1, d) if cfg.num_style else None
        self.studio = nn.Embedding(cfg.num_studio + 1, d) if cfg.num_studio else None
        if cfg.conditioning == "token":
            layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, activation="gelu",
                                               batch_first=True, norm_first=True)
            self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
            self.norm = nn.LayerNorm(d)
        else:
            self.blocks = nn.ModuleList(AdaLNBlock(d, cfg.heads, cfg.ff, cfg.dropout) for _ in range(cfg.layers))
            self.norm = nn.LayerNorm(d, elementwise_affine=False)
            self.final_modulation = nn.Linear(d, 2 * d)
            nn.init.zeros_(self.final_modulation.weight)
            nn.init.zeros_(self.final_modulation.bias)
        self.out_conv = nn.Conv1d(d, cfg.feature_dim, kernel_size=3, padding=1)
        self.register_buffer("pos", sinusoid(torch.arange(cfg.max_frames + 1), d), persistent=False)
        self.register_buffer("alpha_bar", ALPHA_BAR.float(), persistent=False)

    def forward(self, x: torch.Tensor, t: torch.Tensor, content: torch.Tensor | None = None,
                style: torch.Tensor | None = None, studio: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, F, 263) noisy normalised features, t (B,) diffusion steps → x0 estimate (B, F, 263).

        content / style (B,) long label indices; omitted (or 0) means unconditional, the token
        that classifier-free dropout trained. studio (B,): a model with studios takes its
        `default_studio` when omitted (0: any studio).
        """
        b, f, _ = x.shape
        if f > self.cfg.max_frames:
            raise ValueError(f"{f} frames exceed the model's max_frames={self.cfg.max_frames}")
        cond = self.time_mlp(sinusoid(t, self.cfg.width))  # (B, d)
        none = torch.zeros(b, dtype=torch.long, device=x.device)  # label 0: the dropped-label token
        if self.content is not None:
            cond = cond + self.content(none if content is None else content)
        if self.style is not None:
            cond = cond + self.style(none if style is None else style)
        if self.studio is not None:
            cond = cond + self.studio(none + self.cfg.default_studio if studio is None else studio)
        h = self.in_conv(x.transpose(1, 2)).transpose(1, 2)  # (B, F, d)
        if self.cfg.conditioning == "token":
            h = torch.cat([cond[:, None], h], dim=1) + self.pos[: f + 1]
            h = self.norm(self.encoder(h))[:, 1:]  # drop the condition token
        else:
            h = h + self.pos[1 : f + 1]
            c = nn.functional.silu(cond)
            for block in self.blocks:
                h = block(h, c)
            shift, scale = self.final_modulation(c)[:, None].chunk(2, dim=-1)
            h = self.norm(h) * (1 + scale) + shift
        out = self.out_conv(h.transpose(1, 2)).transpose(1, 2)
        if self.cfg.output == "x0":
            return out
        ab = self.alpha_bar[t].to(x.dtype)[:, None, None]
        return ab.sqrt() * x - (1 - ab).sqrt() * out

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


def with_labels(model: Denoiser, num_content: int, num_style: int) -> Denoiser:
    """A copy of the labelled model with at least num_content / num_style labels: each new label's
    embedding starts as the dropped-label token's (row 0), so the copy denoises as the model did, and a
    fine-tune teaches the new label from there."""
    cfg = model.cfg
    if not cfg.num_content or not cfg.num_style:
        raise ValueError("an unconditional model has no labels to add to; train a labelled one")
    grown = Denoiser(ModelConfig.from_dict({**cfg.to_dict(), "num_content": max(num_content, cfg.num_content),
                                            "num_style": max(num_style, cfg.num_style)}))
    state = model.state_dict()
    for name in ("content", "style"):
        old = state[f"{name}.weight"]
        new = old[:1].repeat(getattr(grown, name).num_embeddings, 1)
        new[: len(old)] = old
        state[f"{name}.weight"] = new
    grown.load_state_dict(state)
    return grown.train(model.training).requires_grad_(any(p.requires_grad for p in model.parameters()))


def with_studios(model: Denoiser, num_studio: int = 2, default_studio: int = 1, spread: float = 0.0) -> Denoiser:
    """A copy of the model with a studio label (`ModelConfig.num_studio`) whose embeddings start at zero, so the
    copy denoises exactly as the model did for the dropped and the default studio; a fine-tune teaches them. Calls
    that give no studio use `default_studio`. spread > 0: the other studios' rows start this far from zero in a
    fixed random direction each, so their takes are apart from the first step (a fine-tune's lr hardly moves a row)."""
    if model.cfg.num_studio:
        return model
    grown = Denoiser(ModelConfig.from_dict({**model.cfg.to_dict(), "num_studio": num_studio,
                                            "default_studio": default_studio}))
    rows = torch.zeros(num_studio + 1, model.cfg.width)
    if spread > 0:
        others = [k for k in range(1, num_studio + 1) if k != default_studio]
        way = torch.randn(len(others), model.cfg.width, generator=torch.Generator().manual_seed(0))
        rows[others] = spread * way / way.norm(dim=1, keepdim=True)
    state = {**model.state_dict(), "studio.weight": rows}
    grown.load_state_dict(state)
    return grown.train(model.training).requires_grad_(any(p.requires_grad for p in model.parameters()))
