"""Diffusion Noise Optimization (Karunratanakul et al. 2024, Algorithm 1), one step at a time.

The start latent z (B, F, 263) of the deterministic DDIM chain is the optimisation variable:

    x0    = DDIM(z)                                            (differentiable, K model calls)
    L(z)  = criterion(joints(x0), x0) + λ_decorr R(z) + λ_cont ‖z − z_start‖₂        per sample
    g     = ∇z L / ‖∇z L‖₂                                     (per sample, unit L2 norm)
    z     ← Adam(z, g, lr_i);   z ← z + γ (lr_i / lr) ε         (perturbation decays with the lr)

lr_i is a linear warm-up over `warmup` steps times a cosine decay to 0 over `steps` steps.
R is the multi-scale decorrelation of z along time (`decorrelation`). `DNO.step()` runs one
iteration and returns a `StepInfo`; `DNO.run()` is a loop over it with early stopping and
cancellation between steps. A batch holds `trials` independent starts per sample; the best trial
(lowest total loss seen) is kept.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint

from dno.prior.diffusion import ddim_sample, ddim_timesteps

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


@dataclass(frozen=True)
class DNOConfig:
    """Settings of one DNO run. Paper defaults except where a field says otherwise."""

    steps: int = 300  # length of the lr schedule (and the maximum number of steps of `run`)
    lr: float = 0.05
    warmup: int = 50  # linear warm-up steps (0: none)
    cosine: bool = True  # cosine decay of the lr to 0 over `steps`
    perturb: float = 0.0  # γ: std of the noise added to z after each step, scaled by lr_i / lr
    lambda_decorr: float = 1e3
    lambda_cont: float = 0.0  # weight of ‖z − z_start‖₂ (content-preserving edits)
    ddim_steps: int = 10
    student: bool | None = False  # decode through the prior's student chain (dno.prior.distill), not ddim_steps of
    # DDIM; None: the student when the prior has one, else the DDIM chain
    grad_checkpoint: bool = False  # recompute the chain in backward: less memory, ~1 more forward
    normalize_grad: bool = True
    optimizer: str = "adam"  # "adam" (the paper's) or "sgd": heavy-ball descent along the normalised gradient
    momentum: float = 0.9  # sgd only
    trials: int = 1  # independent starts per sample; the best is kept
    trial_mix: float = 1.0  # trial t > 0 starts at sqrt(1 − m²) z_init + m ε (1: a fresh seed)
    tol: float = 0.0  # stop once every sample's stop loss (see DNO) is ≤ tol (0: never)
    patience: int = 0  # stop when the best total loss improved < min_improve (relative) for this many steps
    min_improve: float = 1e-3
    seed: int = 0

    def __post_init__(self):
        if self.steps < 1 or self.ddim_steps < 1 or self.trials < 1:
            raise ValueError(f"steps, ddim_steps and trials must be >= 1, got {self.steps}, "
                             f"{self.ddim_steps}, {self.trials}")
        if self.lr <= 0 or self.warmup < 0:
            raise ValueError(f"lr must be > 0 and warmup >= 0, got lr={self.lr}, warmup={self.warmup}")
        if self.optimizer not in ("adam", "sgd"):
            raise ValueError(f"optimizer must be 'adam' or 'sgd', got {self.optimizer!r}")


def lr_at(cfg: DNOConfig, step: int) -> float:
    """Learning rate of step `step` (0-based): lr · min(1, (step + 1) / warmup) · cosine decay.

    The warm-up counts from 1 so that step 0 already moves z; the decay reaches 0 at `cfg.steps`.
    """
    warm = min(1.0, (step + 1) / cfg.warmup) if cfg.warmup > 0 else 1.0
    decay = 0.5 * (1.0 + math.cos(math.pi * min(step, cfg.steps) / cfg.steps)) if cfg.cosine else 1.0
    return cfg.lr * warm * decay


def decorrelation(z: torch.Tensor, stop_at: int = 2) -> torch.Tensor:
    """Multi-scale temporal decorrelation R(z) (B,) of z (B, F, D).

    z is zero-padded along time to P = 2^ceil(log2 F) frames. At each scale s (P_s = P, P/2, ...,
    down to and including `stop_at` frames) the lag-1 circular autocorrelation
    r_s = mean_{t, d} z_s[t, d] · z_s[(t − 1) mod P_s, d] is squared and summed; z_{s+1} averages
    pairs of neighbouring frames of z_s. (The paper pads with fresh noise; zeros keep R deterministic.)
    """
    b, f, d = z.shape
    size = 1 << max(0, (f - 1).bit_length())
    x = torch.cat([z, z.new_zeros(b, size - f, d)], dim=1) if size > f else z
    total = z.new_zeros(b)
    while True:
        total = total + (x * torch.roll(x, shifts=1, dims=1)).mean(dim=(1, 2)).pow(2)
        if size <= stop_at:
            return total
        x = x.reshape(b, size // 2, 2, d).mean(dim=2)
        size //= 2


def normalize_per_sample(g: torch.Tensor, eps: float = 1e-12) -> tuple[torch.Tensor, torch.Tensor]:
    """(g / ‖g_b‖₂, ‖g_b‖₂ (B,)) for a gradient g (B, ...); a zero gradient stays zero."""
    norm = g.flatten(1).norm(dim=1)
    return g / norm.clamp_min(eps).view(-1, *([1] * (g.dim() - 1))), norm


@dataclass(frozen=True)
class StepInfo:
    """What one DNO step saw. Rows are the B·T batch entries (trial t of sample b is row t·B + b).

    terms: name → (B·T,) values at the z that was decoded ("criterion", "decorr", "cont", "total").
    x: normalised features (B, F, 263) and joints (B, F, 22, 3) of each sample's best trial at this step.
    reverted: rows whose loss or gradient was not finite; their z went back to the last finite one.
    """

    step: int
    lr: float
    terms: dict[str, np.ndarray]
    grad_norm: np.ndarray  # (B·T,) before normalisation
    x: torch.Tensor
    joints: np.ndarray
    best_trial: np.ndarray  # (B,) trial index shown in x / joints
    reverted: tuple[int, ...] = ()
    stop_loss: np.ndarray | None = None  # (B,) of the shown trials, when a stop criterion is set

    @property
    def loss(self) -> np.ndarray:
        """Total loss (B·T,)."""
        return self.terms["total"]


@dataclass
class DNOResult:
    """The best z per sample (B, F, 263) with its decoded motion and losses; why the run ended."""

    z: torch.Tensor
    x: torch.Tensor
    joints: np.ndarray
    loss: np.ndarray  # (B,) total loss of the kept z
    steps: int
    reason: str  # "steps" | "tol" | "plateau" | "cancelled" | "stopped"
    history: list[float] = field(default_factory=list)  # mean best criterion per step
    reverted: int = 0
    offsets: np.ndarray | None = None  # (B, F, 22, 3) added to the decoded motion in joints (tasks.solve), if any


class DNO:
    """The optimiser state around one latent batch.

    prior: a `dno.prior.prior.Prior` (its `model`, `to_joints`). criterion: anything with
    `loss(joints (B, F, 22, 3), features (B, F, 263)) -> (B,)` (see dno.optim.criteria); it always sees
    batches of B, one trial at a time. z_init (B, F, 263). z_start (default z_init) anchors the
    λ_cont term. stop: the criterion `cfg.tol` is checked against (default: `criterion`).
    """

    def __init__(self, prior, criterion, z_init: torch.Tensor, cfg: DNOConfig | None = None,
                 z_start: torch.Tensor | None = None, stop=None, denoiser=None,
                 grad_mask: torch.Tensor | None = None):
        if z_init.dim() != 3:
            raise ValueError(f"z_init must be (B, F, D), got {tuple(z_init.shape)}")
        cfg = cfg or DNOConfig()
        if cfg.student is None:
            cfg = replace(cfg, student=getattr(prior, "student", None) is not None)
        self.prior, self.criterion, self.cfg, self.stop = prior, criterion, cfg, stop
        self.denoise = denoiser or (prior.student_denoiser() if cfg.student else prior.model)
        self.timesteps = prior.student_timesteps() if cfg.student else ddim_timesteps(cfg.ddim_steps)
        self.batch = z_init.shape[0]
        self.gen = torch.Generator().manual_seed(cfg.seed)
        z0 = z_init.detach().float()
        starts = [z0]
        for _ in range(1, cfg.trials):
            noise = torch.randn(z0.shape, generator=self.gen)
            starts.append(math.sqrt(max(0.0, 1 - cfg.trial_mix**2)) * z0 + cfg.trial_mix * noise)
        self.z = torch.cat(starts)  # (B·T, F, D)
        anchor = z0 if z_start is None else z_start.detach().float()
        self.z_start = anchor.repeat(cfg.trials, 1, 1)
        self.m = torch.zeros_like(self.z)
        self.v = torch.zeros_like(self.z)
        self.adam_t = torch.zeros(len(self.z))  # per-row step counts (reset by the NaN guard)
        self.lr_scale = torch.ones(len(self.z))  # halved for a row each time the guard fires
        self.last_finite = self.z.clone()
        self.step_count = 0  # steps taken in total
        self.schedule_step = 0  # position in the lr schedule (restartable)
        self.reverted_total = 0
        self._cancel = threading.Event()
        self._reset_best()
        self.set_grad_mask(grad_mask)

    # --- public -----------------------------------------------------------------------------

    def cancel(self) -> None:
        """Ask a running `run()` to stop before its next step (thread-safe)."""
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def update_criterion(self, criterion, stop=None, restart_schedule: bool = False) -> None:
        """Swap the criterion (e.g. a moved drag target) between steps, keeping z and Adam's moments.

        The best-so-far is reset, since losses of different criteria do not compare.
        restart_schedule: start the lr schedule (warm-up and decay) again from step 0.
        """
        self.criterion, self.stop = criterion, stop
        if restart_schedule:
            self.schedule_step = 0
        self._reset_best()

    def set_grad_mask(self, mask: torch.Tensor | np.ndarray | None) -> None:
        """Restrict updates to part of z: the gradient is multiplied by `mask` (broadcastable to z,
        e.g. (F,) or (1, F, 1) per latent frame, 0 = frozen) before it is normalised, so the masked
        entries never move and the unit-norm step goes entirely to the free ones. None: all free."""
        if mask is None:
            self.grad_mask = None
            return
        m = torch.as_tensor(np.asarray(mask, np.float32))
        if m.dim() == 1:
            m = m.view(1, -1, 1)
        try:  # numpy's check: torch.broadcast_shapes imports sympy on its first call (2 s of a first edit)
            np.broadcast_shapes(tuple(m.shape), tuple(self.z.shape))
        except ValueError as e:
            raise ValueError(f"grad_mask of shape {tuple(m.shape)} does not broadcast to z {tuple(self.z.shape)}; "
                             f"pass (F,) per latent frame or a tensor broadcastable to (B, F, D)") from e
        self.grad_mask = m

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (N, F, D) → normalised x0 (N, F, D) through the configured DDIM chain."""
        model = self.denoise
        if self.cfg.grad_checkpoint:
            def model(x, t, inner=self.denoise):
                return checkpoint(inner, x, t, use_reentrant=False)
        return ddim_sample(model, z, self.timesteps)

    def step(self) -> StepInfo:
        """Decode the current z, take one normalised Adam step, and report what was decoded."""
        cfg = self.cfg
        lr = lr_at(cfg, self.schedule_step)
        z = self.z.clone().requires_grad_(True)
        with torch.enable_grad():
            x = self.decode(z)
            joints = self.prior.to_joints(x)
            terms = self._terms(z, x, joints)
            grad, = torch.autograd.grad(terms["total"].sum(), z)
        finite = torch.isfinite(terms["total"]) & torch.isfinite(grad).flatten(1).all(dim=1)
        bad = torch.nonzero(~finite).flatten().tolist()
        grad = torch.where(finite.view(-1, 1, 1), grad, torch.zeros_like(grad))
        if self.grad_mask is not None:
            grad = grad * self.grad_mask
        norm_grad, grad_norm = normalize_per_sample(grad) if cfg.normalize_grad else (grad, grad.flatten(1).norm(dim=1))
        detached = {k: v.detach() for k, v in terms.items()}
        self._track_best(z.detach(), x.detach(), joints.detach(), detached, finite)
        self.last_finite[finite] = z.detach()[finite]
        self._adam(norm_grad, lr, finite)
        if bad:
            self._revert(bad)
        info = self._info(lr, detached, grad_norm, x.detach(), joints.detach(), bad)
        self.step_count += 1
        self.schedule_step += 1
        return info

    def run(self, callback: Callable[[StepInfo], bool | None] | None = None, max_steps: int | None = None) -> DNOResult:
        """Step until the schedule ends, the tolerance or a plateau is reached, or cancel().

        callback(info) is called after every step; returning False stops the run ("stopped").
        """
        reason = "steps"
        limit = max_steps if max_steps is not None else self.cfg.steps - self.schedule_step
        for _ in range(max(0, limit)):
            if self.cancelled:
                reason = "cancelled"
                break
            info = self.step()
            if callback is not None and callback(info) is False:
                reason = "stopped"
                break
            done = self._converged(info)
            if done:
                reason = done
                break
        return self.result(reason)

    def result(self, reason: str = "stopped") -> DNOResult:
        """The best z of each sample so far (B, F, D) and its decoded motion.

        After reason "tol" it is the z of the last step instead: the one that met the tolerance
        (an earlier z with a lower total loss may not).
        """
        if self.best_z is None:
            raise RuntimeError("no step has been taken yet; call step() or run() first")
        z, x, joints, loss = self._latest if reason == "tol" else (self.best_z, self.best_x, self.best_joints,
                                                                   self.best_loss)
        return DNOResult(z.clone(), x.clone(), joints.numpy().copy(), loss.numpy().copy(), self.step_count, reason,
                         list(self.history), self.reverted_total)

    # --- internals ----------------------------------------------------------------------------

    def _per_trial(self, crit, joints: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        b = self.batch
        parts = [crit.loss(joints[i : i + b], x[i : i + b]) for i in range(0, len(x), b)]
        out = torch.cat(parts)
        if out.shape != (len(x),):
            raise ValueError(f"criterion {type(crit).__name__} returned shape {tuple(out.shape)}, "
                             f"expected ({b},) per trial: loss() must return one value per sample")
        return out

    def _terms(self, z: torch.Tensor, x: torch.Tensor, joints: torch.Tensor) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        crit = self._per_trial(self.criterion, joints, x)
        zero = torch.zeros_like(crit)
        decorr = decorrelation(z) if cfg.lambda_decorr > 0 else zero
        cont = (z - self.z_start).flatten(1).norm(dim=1) if cfg.lambda_cont > 0 else zero
        total = crit + cfg.lambda_decorr * decorr + cfg.lambda_cont * cont
        return {"criterion": crit, "decorr": decorr, "cont": cont, "total": total}

    def _direction(self, g: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """The update direction of the finite rows: Adam's m̂ / (√v̂ + ε), or the heavy-ball velocity."""
        if self.cfg.optimizer == "sgd":
            self.m = torch.where(rows, self.cfg.momentum * self.m + g, self.m)
            return self.m
        b1, b2 = ADAM_BETAS
        self.m = torch.where(rows, b1 * self.m + (1 - b1) * g, self.m)
        self.v = torch.where(rows, b2 * self.v + (1 - b2) * g * g, self.v)
        t = self.adam_t.clamp_min(1).view(-1, 1, 1)
        return (self.m / (1 - b1**t)) / ((self.v / (1 - b2**t)).sqrt() + ADAM_EPS)

    def _adam(self, g: torch.Tensor, lr: float, finite: torch.Tensor) -> None:
        """One optimiser update of the finite rows (per-row Adam bias correction); then the perturbation."""
        rows = finite.view(-1, 1, 1)
        self.adam_t = self.adam_t + finite.float()
        step = (lr * self.lr_scale).view(-1, 1, 1) * self._direction(g, rows)
        z = torch.where(rows, self.z - step, self.z)
        if self.cfg.perturb > 0:
            scale = self.cfg.perturb * lr / self.cfg.lr
            z = z + torch.where(rows, scale * torch.randn(z.shape, generator=self.gen), torch.zeros_like(z))
        self.z = z

    def _revert(self, rows: list[int]) -> None:
        """NaN guard: rows go back to their last finite z, with fresh Adam moments and half the lr."""
        idx = torch.tensor(rows)
        self.z[idx] = self.last_finite[idx]
        self.m[idx] = 0.0
        self.v[idx] = 0.0
        self.adam_t[idx] = 0.0
        self.lr_scale[idx] *= 0.5
        self.reverted_total += len(rows)

    def _reset_best(self) -> None:
        self.best_z = self.best_x = self.best_joints = None
        self.best_loss = torch.full((self.batch,), math.inf)
        self.history: list[float] = []
        self._plateau_ref, self._plateau_since = math.inf, 0

    def _track_best(self, z, x, joints, terms, finite) -> None:
        """Keep, per sample, the (z, motion) of the lowest finite total loss over trials and steps."""
        b, trials = self.batch, self.cfg.trials
        total = torch.where(finite, terms["total"], torch.full_like(terms["total"], math.inf)).view(trials, b)
        loss, trial = total.min(dim=0)
        rows = trial * b + torch.arange(b)
        better = loss < self.best_loss
        if self.best_z is None:
            self.best_z, self.best_x, self.best_joints = z[rows].clone(), x[rows].clone(), joints[rows].clone()
        self.best_z[better], self.best_x[better] = z[rows][better], x[rows][better]
        self.best_joints[better] = joints[rows][better]
        self.best_loss = torch.where(better, loss, self.best_loss)
        crit = terms["criterion"].view(trials, b).gather(0, trial[None])[0]
        self.history.append(float(crit.mean()))
        self._shown = rows
        self._latest = (z[rows], x[rows], joints[rows], loss)

    def _info(self, lr, terms, grad_norm, x, joints, bad) -> StepInfo:
        rows = self._shown
        stop_loss = None
        if self.stop is not None or self.cfg.tol > 0:
            crit = self.stop or self.criterion
            with torch.no_grad():
                stop_loss = crit.loss(joints[rows], x[rows]).numpy()
        return StepInfo(self.step_count, lr, {k: v.numpy() for k, v in terms.items()}, grad_norm.numpy(),
                        x[rows], joints[rows].numpy(), (rows // self.batch).numpy(), tuple(bad), stop_loss)

    def _converged(self, info: StepInfo) -> str:
        """'tol' | 'plateau' | '' after a step."""
        cfg = self.cfg
        if cfg.tol > 0 and info.stop_loss is not None and bool(np.all(info.stop_loss <= cfg.tol)):
            return "tol"
        if cfg.patience > 0:
            best = float(self.best_loss.mean())
            if best < self._plateau_ref * (1 - cfg.min_improve):
                self._plateau_ref, self._plateau_since = best, 0
            else:
                self._plateau_since += 1
                if self._plateau_since >= cfg.patience:
                    return "plateau"
        return ""
