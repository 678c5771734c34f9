"""Gaussian diffusion with a cosine schedule, deterministic DDIM (eta = 0) and DDIM inversion.

The model predicts x0. With alpha_bar(t) the cumulative signal level (Nichol & Dhariwal 2021):
    q(x_t | x0) = N(sqrt(ab_t) x0, (1 - ab_t) I)                                   (forward)
    eps_hat     = (x_t - sqrt(ab_t) x0_hat) / sqrt(1 - ab_t)                       (DDIM eq. 9)
    x_prev      = sqrt(ab_prev) x0_hat + sqrt(1 - ab_prev) eps_hat                 (DDIM eq. 12, eta 0)
`ddim_step` is those two lines; sampling takes it towards x0, inversion (ab_prev → ab_next) towards noise.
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


def _denoise(model: Denoise, x: torch.Tensor, t: int) -> torch.Tensor:
    """The model's x0 (B, F, D) for x_t (B, F, D) at training step t."""
    return model(x, torch.full((x.shape[0],), t, dtype=torch.long, device=x.device))


def ddim_step(x_t: torch.Tensor, x0_hat: torch.Tensor, ab_t: torch.Tensor, ab_to: torch.Tensor) -> torch.Tensor:
    """x_t (B, F, D) at level ab_t moved to level ab_to along the deterministic DDIM path through x0_hat.

    ab_to above ab_t is a sampling step (towards x0), below it an inversion step (towards noise).
    """
    eps_hat = (x_t - ab_t.sqrt() * x0_hat) / (1 - ab_t).sqrt()  # DDIM eq. 9, solved for eps
    return ab_to.sqrt() * x0_hat + (1 - ab_to).sqrt() * eps_hat  # DDIM eq. 12 with sigma_t = 0


def ddim_sample(model: Denoise, z: torch.Tensor, timesteps: list[int],
                callback: Callable[[int, torch.Tensor], None] | None = None) -> torch.Tensor:
    """Deterministic DDIM from the start latent z (B, F, D) at timesteps[0] → x0 (B, F, D).

    Differentiable with respect to z; returns the last x0 prediction.
    """
    ab = ALPHA_BAR.to(z.device).to(z.dtype)
    x = z
    x0 = z
    for i, t in enumerate(timesteps):
        x0 = _denoise(model, x, t)
        if callback is not None:
            callback(i, x0)
        if i + 1 == len(timesteps):
            break
        x = ddim_step(x, x0, ab[t], ab[timesteps[i + 1]])
    return x0


def ddim_invert(model: Denoise, x0: torch.Tensor, timesteps: list[int]) -> torch.Tensor:
    """DDIM inversion: clean x0 (B, F, D) → latent z at timesteps[0] that DDIM maps back near x0.

    Runs the chain backwards. The step at t = 0 is skipped: an x0-predicting model's eps at t = 0
    divides by sqrt(1 - ab_0) ~ 0 and blows up, so the walk starts from x0 noised to the second
    last step directly.
    """
    ab = ALPHA_BAR.to(x0.device).to(x0.dtype)
    steps = list(reversed(timesteps))  # ascending
    if len(steps) == 1:
        return x0 * ab[steps[0]].sqrt()
    start = 1 if steps[0] == 0 else 0
    x = x0 * ab[steps[start]].sqrt()  # deterministic: zero noise at the first level
    for t, t_next in zip(steps[start:-1], steps[start + 1:], strict=True):
        x = ddim_step(x, _denoise(model, x, t), ab[t], ab[t_next])
    return x
