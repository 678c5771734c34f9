"""Distribution matching for the one-call student: `python -m dno.prior.dmd --run-dir runs/dmd --init STUDENT`.

Regression on (z, sampler(z)) pairs (`dno.prior.distill`) pulls the one-call map towards the mean of
what the chain makes of nearby latents: its motions are smoother and stiller than the sampler's.
Distribution Matching Distillation (Yin et al., CVPR 2024) adds a loss on the distribution of the
student's outputs instead of on each output: a second denoiser, the *fake* score, is trained online to
denoise the student's own motions; the teacher denoises the real ones. For a student motion x noised
to x_t at a random step t, the teacher's x0 minus the fake's points from where the student's
distribution has mass towards where the teacher's has; x moves along it, normalised by its distance
to the teacher's x0. The regression on the cached pairs stays, at a lower weight, as DMD's does:
it keeps every latent mapped to its own motion (no mode collapse) and the map close to the chain's.

Each step: a batch of pairs (regression, the distill loss terms) and a batch of fresh latents
(distribution matching, and the contact-consistency term: a foot the student marks in contact does
not move); then `fake_updates` steps of the fake score on the student's detached motions. Resumable
(`last.pt` every `save_every` steps), fp16 EMA snapshots (`student_NNNNN.pt`, read by
`dno.prior.distill.attach_student` and `bench.prior --student`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dno.motion.representation import FEATURE_DIM
from dno.prior.diffusion import NUM_TRAIN_STEPS, q_sample
from dno.prior.distill import DistillConfig, contact_still, distill_losses, draw_batch, student_call
from dno.prior.finetune import FineTuneRun, cli, fine_tune
from dno.prior.prior import Prior


@dataclass(frozen=True)
class DMDConfig:
    """Settings of one distribution-matching run (defaults: the recipe in assets/MODEL_CARD.md)."""

    pairs: int = 5120  # the cached pairs of the distillation run (its chunks; the last val_chunks held out)
    pair_batch: int = 32  # pairs per chunk, as the distillation run made them
    val_chunks: int = 2
    target: str = "locked"
    steps: int = 3000
    stop_at: int = 0
    batch: int = 8  # pairs for the regression and fresh latents for the distribution matching, each
    lr: float = 5e-5
    lr_fake: float = 1e-4
    warmup: int = 20
    ema: float = 0.99
    fake_updates: int = 1
    t_min: int = 20  # the diffusion steps of the matching's noise, drawn uniformly
    t_max: int = 980
    w_dm: float = 1.0
    w_reg: float = 0.25  # the regression terms' weight (distill_losses)
    w_contact_still: float = 1.0  # on the fresh latents' motions
    save_every: int = 25
    snapshot_every: int = 100
    seed: int = 0

    def distill(self) -> DistillConfig:
        return DistillConfig(pairs=self.pairs, pair_batch=self.pair_batch, val_chunks=self.val_chunks,
                             target=self.target, w_pos=0.1, w_contact_still=self.w_contact_still)


def dm_loss(teacher: Prior, fake: torch.nn.Module, x: torch.Tensor, t: torch.Tensor,
            noise: torch.Tensor) -> torch.Tensor:
    """DMD's distribution-matching loss of the student's motions x (B, F, 263): its gradient in x is
    (fake x0 - teacher x0) / mean |x - teacher x0|, per sample."""
    with torch.no_grad():
        xt = q_sample(x.detach(), t, noise)
        real, fake_x0 = teacher.model(xt, t), fake(xt, t)
        norm = (x.detach() - real).abs().mean(dim=(1, 2), keepdim=True).clamp(min=1e-3)
        grad = (fake_x0 - real) / norm
    return 0.5 * (x - (x.detach() - grad)).square().mean()


def start(teacher: Prior, cfg: DMDConfig) -> FineTuneRun:
    """A run whose student starts from teacher.student and whose fake score starts from the teacher."""
    student = copy.deepcopy(teacher.student).train().requires_grad_(True)
    ema = copy.deepcopy(teacher.student).eval().requires_grad_(False)
    fake = copy.deepcopy(teacher.model).train().requires_grad_(True)
    opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=0.0, betas=(0.0, 0.999))
    opt_fake = torch.optim.AdamW(fake.parameters(), lr=cfg.lr_fake, weight_decay=0.0, betas=(0.0, 0.999))
    return FineTuneRun(student, ema, fake, opt, opt_fake, "dmd_config")


def fake_step(run: FineTuneRun, x: torch.Tensor, gen: torch.Generator) -> float:
    """One denoising step of the fake score (run.other) on the student's motions x (detached)."""
    t = torch.randint(0, NUM_TRAIN_STEPS, (x.shape[0],), generator=gen)
    noise = torch.randn(x.shape, generator=gen)
    loss = (run.other(q_sample(x, t, noise), t) - x).square().mean()
    run.opt_other.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(run.other.parameters(), 1.0)
    run.opt_other.step()
    return float(loss.detach())


def train_dmd(run_dir: Path, teacher: Prior, pairs_dir: Path, cfg: DMDConfig, log) -> FineTuneRun:
    """Resumable: distribution matching plus the pairs' regression until cfg.steps (or stop_at)."""
    dcfg, st = cfg.distill(), teacher.student_t

    def step(run: FineTuneRun, pairs, rng: np.random.Generator, gen: torch.Generator) -> dict[str, float]:
        batch = draw_batch(pairs, cfg.batch, rng)
        z = torch.randn(cfg.batch, batch.z.shape[1], FEATURE_DIM, generator=gen)
        pred = student_call(run.student, torch.cat([batch.z, z]), st)
        x = pred[cfg.batch:]
        t = torch.randint(cfg.t_min, cfg.t_max + 1, (cfg.batch,), generator=gen)
        run.other.eval()
        terms = {"reg": cfg.w_reg * distill_losses(teacher, pred[: cfg.batch], batch.target, dcfg)["total"],
                 "dm": cfg.w_dm * dm_loss(teacher, run.other, x, t, torch.randn(x.shape, generator=gen)),
                 "still": cfg.w_contact_still * contact_still(teacher, x)}
        run.update_student(sum(terms.values()), cfg.lr * min(1.0, (run.step + 1) / cfg.warmup), cfg.ema)
        run.other.train()
        fake = [fake_step(run, x.detach(), gen) for _ in range(cfg.fake_updates)]
        return {"frames": batch.z.shape[1], **{k: float(v.detach()) for k, v in terms.items()}, "fake": fake[-1]}

    return fine_tune(run_dir, teacher, pairs_dir, cfg, log, start(teacher, cfg), step)


def main(argv: list[str] | None = None) -> None:
    args, cfg, teacher, log = cli(argv, "Distribution matching for the one-call student.", DMDConfig, "runs/dmd")
    train_dmd(args.run_dir, teacher, args.pairs_dir, cfg, log)


if __name__ == "__main__":
    main()
