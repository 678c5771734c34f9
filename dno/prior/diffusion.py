"""Gaussian diffusion with a cosine schedule, deterministic DDIM (eta = 0) and DDIM inversion.

The model predicts x0. With alpha_bar(t) the cumulative signal level (Nichol & Dhariwal 2021):
    q(x_t | x0) = N(sqrt(ab_t) x0, (1 - ab_t) I)                                   (forward)
    eps_hat     = (x_t - sqrt(ab_t) x0_hat) / sqrt(1 - ab_t)                       (DDIM eq. 9)
    x_prev      = sqrt(ab_prev) x0_hat + sqrt(1 - ab_prev) eps_hat                 (DDIM eq. 12, eta 0)
The sampler is one plain differentiable function; callers wrap it in `torch.no_grad()` when they
do not need gradients (DNO back-propagates through it).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

NUM_TRAIN_STEPS = 1000
Denoise = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t (B,F,D), t (B,)) -> x0


def _cosine_f(u: torch.Tensor, s: float = 0.008) -> torch.Tensor:
    """Nichol & Dhariwal's f(u) = cos²((u + s) / (1 + s) · π/2) at times u in [0, 1]; alpha_bar = f(u) / f(0)."""
    return torch.cos((u + s) / (1 + s) * math.pi / 2) ** 2


def cosine_alpha_bar(num_steps: int = NUM_TRAIN_STEPS, s: float = 0.008) -> torch.Tensor:
    """alpha_bar (num_steps,) float64 of the cosine schedule, betas clipped at 0.999."""
    f = _cosine_f(torch.arange(num_steps + 1, dtype=torch.float64) / num_steps, s)
    betas = (1 - f[1:] / f[:-1]).clamp(max=0.999)
    return torch.cumprod(1 - betas, dim=0)


ALPHA_BAR = cosine_alpha_bar()
LOG_SNR = torch.log(ALPHA_BAR / (1 - ALPHA_BAR))  # (1000,) of the training steps


def q_sample(x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """Noise x0 (B, F, D) to steps t (B,)."""
    ab = ALPHA_BAR.to(x0.device)[t].to(x0.dtype)[:, None, None]
    return ab.sqrt() * x0 + (1 - ab).sqrt() * noise


def ddim_timesteps(n: int, num_train: int = NUM_TRAIN_STEPS, shift: float = 1.0) -> list[int]:
    """n training steps, strictly descending: the chain starts at the noisiest step.

    shift = 1: evenly spaced; for n >= 2 the last model call is at step 0 (n=4 → [999, 666, 333, 0]);
    for n = 1 the single call is at num_train - 1, a one-step x0 regression from noise.
    shift = k > 1: evenly spaced in the time of the cosine schedule whose SNR is divided by k²
    (Hoogeboom et al. 2023, "simple diffusion"), each mapped to the training step of nearest
    log-SNR. High-dimensional data (120 frames x 263 features) is still identifiable at an SNR
    where the cosine schedule is nearly over, so that is where a sample picks its mode; the shift
    puts more of the n steps there.
    """
    if n < 1 or n > num_train:
        raise ValueError(f"DDIM steps must be in 1..{num_train}, got {n}")
    if shift < 1:
        raise ValueError(f"timestep shift must be >= 1, got {shift}")
    if n == 1:
        return [num_train - 1]
    even = [round(i * (num_train - 1) / (n - 1)) for i in range(n - 1, -1, -1)]
    if shift == 1:
        return even
    steps = shifted_steps(torch.tensor(even, dtype=torch.float64) / (num_train - 1), shift).tolist()
    steps[0], steps[-1] = num_train - 1, 0
    for i in range(1, n - 1):  # strictly descending, leaving room below for the rest
        steps[i] = max(min(steps[i], steps[i - 1] - 1), n - 1 - i)
    return steps


def shifted_steps(u: torch.Tensor, shift: float) -> torch.Tensor:
    """Times u in [0, 1] of the cosine schedule with SNR / shift² → the training steps (long) of
    nearest log-SNR. u uniform gives the shifted schedule's training distribution."""
    u = u.double()
    ab = (_cosine_f(u) / _cosine_f(torch.zeros(()))).clamp(1e-20, 1 - 1e-12)  # the continuous schedule
    target = torch.log(ab / (1 - ab)) - 2 * math.log(shift)
    return (LOG_SNR[None] - target[:, None]).abs().argmin(1)


def ddim_sample(model: Denoise, z: torch.Tensor, timesteps: list[int],
                callback: Callable[[int, torch.Tensor], None] | None = None) -> torch.Tensor:
    """Deterministic DDIM from the start latent z (B, F, D) at timesteps[0] → x0 (B, F, D).

    Differentiable with respect to z; returns the last x0 prediction.
    """
    ab = ALPHA_BAR.to(z.device)
    x = z
    x0 = z
    for i, t in enumerate(timesteps):
        tt = torch.full((z.shape[0],), t, dtype=torch.long, device=z.device)
        x0 = model(x, tt)
        if callback is not None:
            callback(i, x0)
        if i + 1 == len(timesteps):
            break
        a_t, a_prev = ab[t].to(z.dtype), ab[timesteps[i + 1]].to(z.dtype)
        eps = (x - a_t.sqrt() * x0) / (1 - a_t).sqrt()
        x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return x0


def ddim_invert(model: Denoise, x0: torch.Tensor, timesteps: list[int]) -> torch.Tensor:
    """DDIM inversion: clean x0 (B, F, D) → latent z at timesteps[0] that DDIM maps back near x0.

    Runs the chain backwards. The step at t = 0 is skipped: an x0-predicting model's eps at t = 0
    divides by sqrt(1 - ab_0) ~ 0 and blows up, so the walk starts from x0 noised to the second
    last step directly.
    """
    ab = ALPHA_BAR.to(x0.device)
    steps = list(reversed(timesteps))  # ascending
    if len(steps) == 1:
        return x0 * ab[steps[0]].to(x0.dtype).sqrt()
    start = 1 if steps[0] == 0 else 0
    x = x0 * ab[steps[start]].to(x0.dtype).sqrt()  # deterministic: zero noise at the first level
    for i in range(start, len(steps) - 1):
        t, t_next = steps[i], steps[i + 1]
        tt = torch.full((x0.shape[0],), t, dtype=torch.long, device=x0.device)
        x0_hat = model(x, tt)
        a_t, a_next = ab[t].to(x0.dtype), ab[t_next].to(x0.dtype)
        eps = (x - a_t.sqrt() * x0_hat) / (1 - a_t).sqrt()
        x = a_next.sqrt() * x0_hat + (1 - a_next).sqrt() * eps
    return x
