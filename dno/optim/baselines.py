"""Baselines that share DNO's criteria, run in the same harness as DNO.

- `loss_guided`: loss-guided diffusion as GMD (Karunratanakul et al. 2023) does it: at every DDIM
  step the criterion's gradient on the predicted x0 moves that prediction before the step is taken.
- `sdedit`: noise the observed motion's features to step t, then denoise with DDIM (Meng et al. 2022).
- `no_prior`: optimise the joints directly: criterion + acceleration smoothness + bone lengths.
- `smooth`: temporal Gaussian smoothing of the observed joints.

Joints are (B, F, 22, 3) metres in the canonical placement; features are normalised (B, F, 263).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from dno.motion.representation import FEATURE_DIM, joints_to_features
from dno.motion.skeleton import PARENTS
from dno.optim.criteria import Criterion
from dno.prior.diffusion import ALPHA_BAR, NUM_TRAIN_STEPS, ddim_sample, ddim_timesteps, q_sample


def _guide(prior, criterion: Criterion, x0: torch.Tensor, scale: float, iters: int, normalize: bool) -> torch.Tensor:
    """x0 (B, F, 263) after `iters` gradient steps on the criterion: −scale ∇, or with normalize a step
    of L2 length `scale` along −∇ per sample (the plain gradient is badly conditioned: root velocities
    move every later frame)."""
    for _ in range(iters):
        x0 = x0.detach().requires_grad_(True)
        with torch.enable_grad():
            loss = criterion.loss(prior.to_joints(x0), x0).sum()
            grad, = torch.autograd.grad(loss, x0)
        grad = torch.nan_to_num(grad)
        if normalize:
            grad = grad / grad.flatten(1).norm(dim=1).clamp_min(1e-12).view(-1, 1, 1)
        x0 = x0 - scale * grad
    return x0.detach()


def loss_guided(prior, criterion: Criterion, z: torch.Tensor, ddim_steps: int = 10, scale: float = 1.0,
                iters: int = 1, last_step: bool = True, normalize: bool = False) -> torch.Tensor:
    """Loss-guided DDIM from z (B, F, 263) → normalised x0 (B, F, 263).

    At each step x0_hat = model(x_t, t) is moved by `iters` steps of −scale ∇ criterion(x0_hat); the
    DDIM step then uses the guided x0 (and the ε it implies). last_step=False leaves the final x0
    unguided (guidance only steers the chain).
    """
    ts = ddim_timesteps(ddim_steps)
    ab = ALPHA_BAR
    x = z.detach()
    x0 = x
    for i, t in enumerate(ts):
        tt = torch.full((len(z),), t, dtype=torch.long)
        with torch.no_grad():
            x0 = prior.model(x, tt)
        last = i + 1 == len(ts)
        if not last or last_step:
            x0 = _guide(prior, criterion, x0, scale, iters, normalize)
        if last:
            break
        a_t, a_prev = ab[t].float(), ab[ts[i + 1]].float()
        eps = (x - a_t.sqrt() * x0) / (1 - a_t).sqrt()
        x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return x0


def features_of(prior, joints: np.ndarray) -> torch.Tensor:
    """Normalised features (B, F, 263) of joints (B, F, 22, 3) on the prior's skeleton."""
    feats = np.stack([joints_to_features(j, prior.offsets) for j in np.asarray(joints)])
    return prior.normalize(torch.as_tensor(feats))


def sdedit_timesteps(t0: int, steps: int) -> list[int]:
    """`steps` DDIM steps from t0 down to 0, evenly spaced, descending."""
    if not 0 < t0 < NUM_TRAIN_STEPS:
        raise ValueError(f"SDEdit's start step must be in 1..{NUM_TRAIN_STEPS - 1}, got {t0}")
    n = max(2, steps)
    return sorted({round(t0 * i / (n - 1)) for i in range(n)}, reverse=True)


def sdedit(prior, joints: np.ndarray, t0: int, ddim_steps: int = 10, seed: int = 0) -> torch.Tensor:
    """SDEdit: features of joints (B, F, 22, 3) noised to step t0, denoised by DDIM → normalised x0."""
    x0 = features_of(prior, joints)
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(seed))
    xt = q_sample(x0, torch.full((len(x0),), t0, dtype=torch.long), noise)
    with torch.no_grad():
        return ddim_sample(prior.model, xt, sdedit_timesteps(t0, ddim_steps))


def no_prior(criterion: Criterion, init: np.ndarray, bone_lengths: np.ndarray, steps: int = 300, lr: float = 0.01,
             w_smooth: float = 100.0, w_bone: float = 1.0) -> np.ndarray:
    """Direct optimisation of the joints (B, F, 22, 3) from `init` with Adam:
    criterion + w_smooth · mean |second difference|² (m²) + w_bone · mean (|bone| − length)² (m²).

    bone_lengths (22,) of the skeleton (index = child joint; index 0 unused).
    """
    j = torch.tensor(np.asarray(init, np.float32), requires_grad=True)
    lengths = torch.as_tensor(np.asarray(bone_lengths, np.float32)[1:])
    opt = torch.optim.Adam([j], lr=lr)
    dummy = torch.zeros(j.shape[0], j.shape[1], FEATURE_DIM)
    for _ in range(steps):
        acc = j[:, 2:] - 2 * j[:, 1:-1] + j[:, :-2]
        bones = (j[:, :, 1:] - j[:, :, list(PARENTS[1:])]).norm(dim=-1)
        loss = (criterion.loss(j, dummy) + w_smooth * acc.square().sum(-1).flatten(1).mean(-1)
                + w_bone * (bones - lengths).square().flatten(1).mean(-1))
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    return j.detach().numpy()


def smooth(joints: np.ndarray, sigma: float = 2.0) -> np.ndarray:
    """Temporal Gaussian smoothing (σ in frames) of joints (B, F, 22, 3)."""
    return gaussian_filter1d(np.asarray(joints, np.float32), sigma, axis=1, mode="nearest")
