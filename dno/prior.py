"""The trained prior as one object: denoiser + normalisation + skeleton + labels, saved as one file.

`Prior.decode(z, steps)` is the deterministic DDIM map from a latent to normalised features, the
map DNO optimises through; `Prior.to_joints` turns normalised features into joints (differentiable).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dno.diffusion import ddim_sample, ddim_timesteps
from dno.model import Denoiser, ModelConfig
from dno.representation import FEATURE_DIM, SLICES, features_to_joints

ASSET = Path(__file__).resolve().parent.parent / "assets" / "prior.pt"


def feature_stats(features: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (263,) over all frames; std is averaged within each feature group (as
    HumanML3D does) so that near-constant coordinates are not blown up by normalisation."""
    allf = np.concatenate(features).astype(np.float64)
    mean, std = allf.mean(0), allf.std(0)
    for name, s in SLICES.items():
        if name not in ("root_rot_vel", "root_y"):
            std[s] = std[s].mean()
    return mean.astype(np.float32), np.maximum(std, 1e-3).astype(np.float32)


@dataclass
class Prior:
    model: Denoiser
    mean: torch.Tensor  # (263,)
    std: torch.Tensor  # (263,)
    offsets: np.ndarray  # (22, 3) canonical skeleton
    content_names: list[str]
    style_names: list[str]
    ddim_steps: int = 10
    info: dict | None = None
    # The DDIM spacing of `sample` (`dno.diffusion.ddim_timesteps`' shift): > 1 spends more of the
    # steps at the low SNR where a sample drawn from noise picks its mode. `decode`, the map DNO
    # optimises through (and dno.optimize, editing), stays evenly spaced: there z is optimised.
    timestep_shift: float = 1.0

    def normalize(self, feats: torch.Tensor) -> torch.Tensor:
        return (feats - self.mean) / self.std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean

    def to_joints(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised features (..., F, 263) → joints (..., F, 22, 3), differentiable."""
        return features_to_joints(self.denormalize(x))

    def denoiser(self, content: int | None = None, style: int | None = None, guidance: float = 1.0):
        """A (x_t, t) → x0 function, conditioned on label indices with classifier-free guidance."""
        if content is None and style is None:
            return self.model

        def guided(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            b = x.shape[0]
            c = torch.full((b,), content or 0, dtype=torch.long)
            s = torch.full((b,), style or 0, dtype=torch.long)
            cond = self.model(x, t, c, s)
            if guidance == 1.0:
                return cond
            uncond = self.model(x, t)
            return uncond + guidance * (cond - uncond)

        return guided

    def decode(self, z: torch.Tensor, steps: int | None = None, **cond) -> torch.Tensor:
        """Latent z (B, F, 263) → normalised x0 (B, F, 263) by deterministic DDIM."""
        return ddim_sample(self.denoiser(**cond), z, ddim_timesteps(steps or self.ddim_steps))

    def sampling_timesteps(self, steps: int | None = None) -> list[int]:
        """The DDIM steps of drawing a sample from noise (default: the prior's own count), with its shift."""
        return ddim_timesteps(steps or self.ddim_steps, shift=self.timestep_shift)

    def label(self, content: str | None, style: str | None) -> dict:
        out = {}
        for key, value, names in (("content", content, self.content_names), ("style", style, self.style_names)):
            if value is not None:
                if value not in names:
                    raise ValueError(f"unknown {key} '{value}'; choose one of: {', '.join(names)}")
                out[key] = names.index(value) + 1
        return out

    def sample(self, n: int, frames: int, seed: int = 0, ddim_steps: int | None = None,
               content: str | None = None, style: str | None = None, guidance: float = 2.0) -> np.ndarray:
        """n motions of `frames` frames → joints (n, frames, 22, 3) float32 (seeded)."""
        return self.to_joints(self.sample_features(n, frames, seed, ddim_steps, content, style, guidance)).numpy()

    def sample_features(self, n: int, frames: int, seed: int = 0, ddim_steps: int | None = None,
                        content: str | None = None, style: str | None = None, guidance: float = 2.0) -> torch.Tensor:
        """Normalised features (n, frames, 263) of n seeded samples."""
        g = torch.Generator().manual_seed(seed)
        z = torch.randn(n, frames, FEATURE_DIM, generator=g)
        cond = self.label(content, style)
        denoise = self.denoiser(guidance=guidance, **cond) if cond else self.model
        with torch.no_grad():
            return ddim_sample(denoise, z, self.sampling_timesteps(ddim_steps))

    def save(self, path: Path, half: bool = True) -> None:
        state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in self.model.state_dict().items()}
        torch.save({"model_config": self.model.cfg.to_dict(), "model": state, "mean": self.mean, "std": self.std,
                    "offsets": self.offsets, "content_names": self.content_names, "style_names": self.style_names,
                    "ddim_steps": self.ddim_steps, "timestep_shift": self.timestep_shift,
                    "info": self.info or {}}, path)


def load_prior(path: Path | str | None = None) -> Prior:
    """Load a prior file (default: the shipped assets/prior.pt) in float32, eval mode.

    A training checkpoint (runs/*/last.pt) also loads: its EMA weights are used.
    """
    path = Path(path or ASSET)
    if not path.exists():
        raise FileNotFoundError(f"no prior at {path}; train one with `python -m dno.train` or pass --ckpt")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = Denoiser(ModelConfig.from_dict(ck["model_config"]))
    weights = ck["ema"] if "ema" in ck else ck["model"]
    model.load_state_dict({k: v.float() for k, v in weights.items()})
    model.eval().requires_grad_(False)
    return Prior(model, ck["mean"].float(), ck["std"].float(), np.asarray(ck["offsets"]), list(ck["content_names"]),
                 list(ck["style_names"]), int(ck.get("ddim_steps", 10)), ck.get("info"),
                 float(ck.get("timestep_shift", 1.0)))
