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

import argparse
import copy
import json
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dno.motion.representation import FEATURE_DIM
from dno.prior.data import load_takes
from dno.prior.distill import (
    DistillConfig,
    attach_student,
    distill_losses,
    draw_batch,
    load_pairs,
    run_logger,
    student_call,
    validation_error,
)
from dno.prior.prior import Prior, load_prior, student_state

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
        weight = np.clip(self.lengths - frames + 1, 0, None).astype(np.float64)
        idx = rng.choice(len(weight), size=size, p=weight / weight.sum())
        starts = [int(rng.integers(0, self.lengths[i] - frames + 1)) for i in idx]
        feats = np.stack([self.features[i][s : s + frames] for i, s in zip(idx, starts, strict=True)])
        return self.prior.normalize(torch.from_numpy(feats).float())


@dataclass
class AdversarialRun:
    student: nn.Module
    ema: nn.Module
    critic: Critic
    opt: torch.optim.Optimizer
    opt_critic: torch.optim.Optimizer
    step: int = 0
    elapsed: float = 0.0
    log: list | None = None
    PARTS = ("student", "ema", "critic", "opt", "opt_critic")

    @staticmethod
    def start(teacher: Prior, cfg: AdversarialConfig, ckpt: Path) -> AdversarialRun:
        student = copy.deepcopy(teacher.student).train().requires_grad_(True)
        ema = copy.deepcopy(teacher.student).eval().requires_grad_(False)
        torch.manual_seed(cfg.seed)
        critic = Critic(cfg.width)
        opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=0.0, betas=(0.5, 0.999))
        opt_critic = torch.optim.AdamW(critic.parameters(), lr=cfg.lr_critic, weight_decay=0.0, betas=(0.5, 0.999))
        run = AdversarialRun(student, ema, critic, opt, opt_critic, log=[])
        if ckpt.exists():
            state = torch.load(ckpt, map_location="cpu", weights_only=False)
            for name in AdversarialRun.PARTS:
                getattr(run, name).load_state_dict(state[name])
            run.step, run.elapsed, run.log = state["step"], state["elapsed"], state["log"]
        return run

    def save(self, ckpt: Path, cfg: AdversarialConfig, student_t: int) -> None:
        tmp = ckpt.with_suffix(".tmp")
        torch.save({**{n: getattr(self, n).state_dict() for n in self.PARTS}, "step": self.step,
                    "elapsed": self.elapsed, "log": self.log, "adversarial_config": asdict(cfg),
                    "student_t": student_t}, tmp)
        os.replace(tmp, ckpt)  # atomic: a crash mid-save keeps the previous checkpoint

    def snapshot(self, path: Path, cfg: AdversarialConfig, student_t: int) -> None:
        torch.save({**student_state(self.ema, student_t), "step": self.step, "adversarial_config": asdict(cfg)},
                   path)


def critic_step(run: AdversarialRun, real: torch.Tensor, fake: torch.Tensor) -> float:
    """One hinge-loss step of the critic: real (B, F, 263) above +1, the student's (detached) below -1."""
    loss = torch.relu(1 - run.critic(real)).mean() + torch.relu(1 + run.critic(fake.detach())).mean()
    run.opt_critic.zero_grad(set_to_none=True)
    loss.backward()
    run.opt_critic.step()
    return float(loss.detach())


def train_adversarial(run_dir: Path, teacher: Prior, pairs_dir: Path, cfg: AdversarialConfig, log,
                      reals: RealWindows | None = None) -> AdversarialRun:
    dcfg = cfg.distill()
    train_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks))
    val_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks, dcfg.chunks))
    if cfg.real == "data" and reals is None:
        reals = RealWindows(teacher)
    st = teacher.student_t
    run_dir.mkdir(parents=True, exist_ok=True)
    run = AdversarialRun.start(teacher, cfg, run_dir / "last.pt")
    if run.step == 0:
        log(f"start: {json.dumps(validation_error(teacher, run.ema, val_pairs, dcfg))} (the initial student)")
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    t0, elapsed0, last_report = time.time(), run.elapsed, time.time()
    while run.step < end:
        rng = np.random.default_rng([cfg.seed, run.step])
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        batch = draw_batch(train_pairs, cfg.batch, rng)
        frames = batch.z.shape[1]
        z = torch.randn(cfg.batch, frames, FEATURE_DIM, generator=gen)
        pred = student_call(run.student, torch.cat([batch.z, z]), st)
        reg = distill_losses(teacher, pred[: cfg.batch], batch.target, dcfg)
        terms = {"reg": cfg.w_reg * reg["total"], "adv": -cfg.w_adv * run.critic(pred).mean()}
        for group in run.opt.param_groups:
            group["lr"] = cfg.lr * min(1.0, (run.step + 1) / cfg.warmup)
        run.opt.zero_grad(set_to_none=True)
        sum(terms.values()).backward()
        torch.nn.utils.clip_grad_norm_(run.student.parameters(), 1.0)
        run.opt.step()
        with torch.no_grad():
            for pe, pm in zip(run.ema.parameters(), run.student.parameters(), strict=True):
                pe.lerp_(pm, 1 - cfg.ema)
        real = reals.batch(2 * cfg.batch, frames, rng) if cfg.real == "data" else \
            draw_batch(train_pairs, 2 * cfg.batch, rng).target
        critic_loss = critic_step(run, real, pred)
        run.step += 1
        run.elapsed = elapsed0 + time.time() - t0
        losses = {k: round(float(v.detach()), 4) for k, v in terms.items()}
        run.log.append({"step": run.step, "frames": frames, **losses, "critic": round(critic_loss, 4)})
        if run.step % cfg.save_every == 0 or run.step == end:
            row = {**run.log[-1], **validation_error(teacher, run.ema, val_pairs, dcfg),
                   "s_per_step": round((time.time() - last_report) / cfg.save_every, 2),
                   "elapsed_s": round(run.elapsed)}
            run.log[-1] = row
            run.save(run_dir / "last.pt", cfg, st)
            log(json.dumps(row))
            last_report = time.time()
        if run.step % cfg.snapshot_every == 0 or run.step == end:
            run.snapshot(run_dir / f"student_{run.step:05d}.pt", cfg, st)
    return run


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="An adversarial loss for the one-call student.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/gan"), help="run folder (resumes)")
    ap.add_argument("--pairs-dir", type=Path, default=Path("runs/student"),
                    help="the distillation run whose cached pairs the regression uses")
    ap.add_argument("--init", type=Path, required=True,
                    help="the student to start from (a snapshot student_*.pt or a prior file that carries one)")
    ap.add_argument("--teacher", type=Path, default=None, help="the teacher prior (default assets/prior.pt)")
    ap.add_argument("--threads", type=int, default=1)
    for f in fields(AdversarialConfig):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = ap.parse_args(argv)
    cfg = replace(AdversarialConfig(), **{f.name: getattr(args, f.name) for f in fields(AdversarialConfig)})
    torch.set_num_threads(args.threads)
    log = run_logger(args.run_dir)
    teacher = attach_student(load_prior(args.teacher), args.init)
    log(f"config {json.dumps(asdict(cfg))} init {args.init}")
    train_adversarial(args.run_dir, teacher, args.pairs_dir, cfg, log)


if __name__ == "__main__":
    main()
