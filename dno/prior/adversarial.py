"""An adversarial loss for the one-call student: `python -m dno.prior.adversarial --run-dir runs/gan --init STUDENT`.

Regression on (z, sampler(z)) pairs (`dno.prior.distill`) averages what the chain makes of nearby
latents, so the one-call student's motion is smoother and stiller than the sampler's. As in
image-to-image translation (pix2pix: an L1 term and a patch critic) and adversarial diffusion
distillation (Sauer et al. 2023), a critic that tells the student's motions from real ones gives
back what averaging loses, while the regression keeps each latent on its own motion.

The critic is a temporal convolutional net on normalised features and their frame differences,
with spectral norm, one logit per stretch of about 1.6 s (a patch critic), hinge loss. Its real
motions are windows of the prior's training takes (`--real data`, the default: real feet stay
planted, so the critic also sees the glide) or the cached teacher targets (`--real teacher`).
Each step: the student on a batch of pairs (regression) and a batch of fresh latents; the critic's
loss on both; then one critic step. Resumable (`last.pt`), fp16 EMA snapshots `student_NNNNN.pt`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dno.motion.representation import FEATURE_DIM
from dno.prior.data import draw_windows, load_takes
from dno.prior.distill import DistillConfig, distill_losses, draw_batch, student_call
from dno.prior.finetune import FineTuneRun, cli, fine_tune
from dno.prior.prior import Prior

REALS = ("data", "teacher")


@dataclass(frozen=True)
class AdversarialConfig:
    """Settings of one adversarial run (defaults: the recipe in assets/MODEL_CARD.md)."""

    pairs: int = 5120  # the distillation run's cached pairs (the last val_chunks held out)
    pair_batch: int = 32
    val_chunks: int = 2
    target: str = "locked"
    real: str = "data"  # the critic's real motions: "data" (training takes) or "teacher" (the pairs' targets)
    steps: int = 3000
    stop_at: int = 0
    batch: int = 8  # pairs (regression) and fresh latents, each
    lr: float = 5e-5
    lr_critic: float = 2e-4
    warmup: int = 20
    ema: float = 0.99
    width: int = 128
    w_adv: float = 0.5
    w_reg: float = 1.0
    w_contact_still: float = 1.0
    save_every: int = 25
    snapshot_every: int = 100
    seed: int = 0

    def __post_init__(self):
        if self.real not in REALS:
            raise ValueError(f"unknown real '{self.real}'; choose one of {REALS}")

    def distill(self) -> DistillConfig:
        return DistillConfig(pairs=self.pairs, pair_batch=self.pair_batch, val_chunks=self.val_chunks,
                             target=self.target, w_pos=0.1, w_contact_still=self.w_contact_still)


class Critic(nn.Module):
    """Normalised features (B, F, 263) → logits (B, ceil(F / 4)), each seeing about 32 frames."""

    def __init__(self, width: int = 128):
        super().__init__()

        def conv(cin: int, cout: int, stride: int) -> nn.Module:
            return nn.utils.parametrizations.spectral_norm(nn.Conv1d(cin, cout, 5, stride=stride, padding=2))

        self.net = nn.Sequential(conv(2 * FEATURE_DIM, width, 1), nn.LeakyReLU(0.2), conv(width, width, 2),
                                 nn.LeakyReLU(0.2), conv(width, 2 * width, 2), nn.LeakyReLU(0.2),
                                 conv(2 * width, 2 * width, 1), nn.LeakyReLU(0.2), conv(2 * width, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        diff = torch.cat([x[:, 1:] - x[:, :-1], torch.zeros_like(x[:, :1])], dim=1)
        return self.net(torch.cat([x, diff], dim=-1).transpose(1, 2))[:, 0]


class RealWindows:
    """Windows of exactly F frames from the training takes, normalised by the prior (what the critic calls real)."""

    def __init__(self, prior: Prior):
        takes = load_takes("train")
        self.features, self.lengths, self.prior = takes.features, takes.lengths(), prior

    def batch(self, size: int, frames: int, rng: np.random.Generator) -> torch.Tensor:
        feats, _ = draw_windows(self.features, self.lengths, size, frames, rng)
        return self.prior.normalize(torch.from_numpy(feats).float())


def start(teacher: Prior, cfg: AdversarialConfig) -> FineTuneRun:
    """A run whose student starts from teacher.student, with a fresh critic (seeded by cfg.seed)."""
    student = copy.deepcopy(teacher.student).train().requires_grad_(True)
    ema = copy.deepcopy(teacher.student).eval().requires_grad_(False)
    torch.manual_seed(cfg.seed)
    critic = Critic(cfg.width)
    opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=0.0, betas=(0.5, 0.999))
    opt_critic = torch.optim.AdamW(critic.parameters(), lr=cfg.lr_critic, weight_decay=0.0, betas=(0.5, 0.999))
    return FineTuneRun(student, ema, critic, opt, opt_critic, "adversarial_config")


def critic_step(run: FineTuneRun, real: torch.Tensor, fake: torch.Tensor) -> float:
    """One hinge-loss step of the critic (run.other): real (B, F, 263) above +1, the student's (detached) below -1."""
    loss = torch.relu(1 - run.other(real)).mean() + torch.relu(1 + run.other(fake.detach())).mean()
    run.opt_other.zero_grad(set_to_none=True)
    loss.backward()
    run.opt_other.step()
    return float(loss.detach())


def train_adversarial(run_dir: Path, teacher: Prior, pairs_dir: Path, cfg: AdversarialConfig, log,
                      reals: RealWindows | None = None) -> FineTuneRun:
    """Resumable: the pairs' regression plus the critic's loss until cfg.steps (or stop_at)."""
    dcfg, st = cfg.distill(), teacher.student_t
    if cfg.real == "data" and reals is None:
        reals = RealWindows(teacher)

    def step(run: FineTuneRun, pairs, rng: np.random.Generator, gen: torch.Generator) -> dict[str, float]:
        batch = draw_batch(pairs, cfg.batch, rng)
        frames = batch.z.shape[1]
        z = torch.randn(cfg.batch, frames, FEATURE_DIM, generator=gen)
        pred = student_call(run.student, torch.cat([batch.z, z]), st)
        terms = {"reg": cfg.w_reg * distill_losses(teacher, pred[: cfg.batch], batch.target, dcfg)["total"],
                 "adv": -cfg.w_adv * run.other(pred).mean()}
        run.update_student(sum(terms.values()), cfg.lr * min(1.0, (run.step + 1) / cfg.warmup), cfg.ema)
        real = reals.batch(2 * cfg.batch, frames, rng) if cfg.real == "data" else \
            draw_batch(pairs, 2 * cfg.batch, rng).target
        critic = critic_step(run, real, pred)
        return {"frames": frames, **{k: float(v.detach()) for k, v in terms.items()}, "critic": critic}

    return fine_tune(run_dir, teacher, pairs_dir, cfg, log, start(teacher, cfg), step)


def main(argv: list[str] | None = None) -> None:
    args, cfg, teacher, log = cli(argv, "An adversarial loss for the one-call student.", AdversarialConfig,
                                  "runs/gan")
    train_adversarial(args.run_dir, teacher, args.pairs_dir, cfg, log)


if __name__ == "__main__":
    main()
