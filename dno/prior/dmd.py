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

import argparse
import copy
import json
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch

from dno.motion.representation import FEATURE_DIM, SLICES
from dno.motion.skeleton import FOOT_JOINTS
from dno.prior.diffusion import ALPHA_BAR, NUM_TRAIN_STEPS
from dno.prior.distill import (
    UNITS,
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


def noised(x: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    ab = ALPHA_BAR[t].float()[:, None, None]
    return ab.sqrt() * x + (1 - ab).sqrt() * noise


def dm_loss(teacher: Prior, fake: torch.nn.Module, x: torch.Tensor, t: torch.Tensor,
            noise: torch.Tensor) -> torch.Tensor:
    """DMD's distribution-matching loss of the student's motions x (B, F, 263): its gradient in x is
    (fake x0 - teacher x0) / mean |x - teacher x0|, per sample."""
    with torch.no_grad():
        xt = noised(x.detach(), t, noise)
        real, fake_x0 = teacher.model(xt, t), fake(xt, t)
        norm = (x.detach() - real).abs().mean(dim=(1, 2), keepdim=True).clamp(min=1e-3)
        grad = (fake_x0 - real) / norm
    return 0.5 * (x - (x.detach() - grad)).square().mean()


def contact_still(teacher: Prior, x: torch.Tensor) -> torch.Tensor:
    """The feet's squared speed where x itself (detached) marks contact, in 1 cm/frame units."""
    joints = teacher.to_joints(x)
    vel = joints[:, 1:, list(FOOT_JOINTS)] - joints[:, :-1, list(FOOT_JOINTS)]
    contact = teacher.denormalize(x)[:, :-1, SLICES["contact"]].detach().clamp(0, 1)
    return (vel.square().sum(-1) * contact).mean() / UNITS.vel_unit**2


@dataclass
class DMDRun:
    student: torch.nn.Module
    ema: torch.nn.Module
    fake: torch.nn.Module
    opt: torch.optim.Optimizer
    opt_fake: torch.optim.Optimizer
    step: int = 0
    elapsed: float = 0.0
    log: list | None = None

    @staticmethod
    def start(teacher: Prior, cfg: DMDConfig, ckpt: Path) -> DMDRun:
        """Resume from ckpt, else the student from teacher.student and the fake score from the teacher."""
        student = copy.deepcopy(teacher.student).train().requires_grad_(True)
        ema = copy.deepcopy(teacher.student).eval().requires_grad_(False)
        fake = copy.deepcopy(teacher.model).train().requires_grad_(True)
        opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=0.0, betas=(0.0, 0.999))
        opt_fake = torch.optim.AdamW(fake.parameters(), lr=cfg.lr_fake, weight_decay=0.0, betas=(0.0, 0.999))
        run = DMDRun(student, ema, fake, opt, opt_fake, log=[])
        if ckpt.exists():
            state = torch.load(ckpt, map_location="cpu", weights_only=False)
            for name in ("student", "ema", "fake", "opt", "opt_fake"):
                getattr(run, name).load_state_dict(state[name])
            run.step, run.elapsed, run.log = state["step"], state["elapsed"], state["log"]
        return run

    def save(self, ckpt: Path, cfg: DMDConfig, student_t: int) -> None:
        tmp = ckpt.with_suffix(".tmp")
        torch.save({**{n: getattr(self, n).state_dict() for n in ("student", "ema", "fake", "opt", "opt_fake")},
                    "step": self.step, "elapsed": self.elapsed, "log": self.log, "dmd_config": asdict(cfg),
                    "student_t": student_t}, tmp)
        os.replace(tmp, ckpt)  # atomic: a crash mid-save keeps the previous checkpoint

    def snapshot(self, path: Path, cfg: DMDConfig, student_t: int) -> None:
        torch.save({**student_state(self.ema, student_t), "step": self.step, "dmd_config": asdict(cfg)}, path)


def fake_step(run: DMDRun, teacher: Prior, x: torch.Tensor, gen: torch.Generator) -> float:
    """One denoising step of the fake score on the student's motions x (detached)."""
    t = torch.randint(0, NUM_TRAIN_STEPS, (x.shape[0],), generator=gen)
    noise = torch.randn(x.shape, generator=gen)
    loss = (run.fake(noised(x, t, noise), t) - x).square().mean()
    run.opt_fake.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(run.fake.parameters(), 1.0)
    run.opt_fake.step()
    return float(loss.detach())


def train_dmd(run_dir: Path, teacher: Prior, pairs_dir: Path, cfg: DMDConfig, log) -> DMDRun:
    dcfg = cfg.distill()
    train_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks))
    val_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks, dcfg.chunks))
    st = teacher.student_t
    run_dir.mkdir(parents=True, exist_ok=True)
    run = DMDRun.start(teacher, cfg, run_dir / "last.pt")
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
        x = pred[cfg.batch:]
        t = torch.randint(cfg.t_min, cfg.t_max + 1, (cfg.batch,), generator=gen)
        run.fake.eval()
        terms = {"reg": cfg.w_reg * reg["total"], "dm": cfg.w_dm * dm_loss(teacher, run.fake, x, t,
                                                                            torch.randn(x.shape, generator=gen)),
                 "still": cfg.w_contact_still * contact_still(teacher, x)}
        total = sum(terms.values())
        lr_scale = min(1.0, (run.step + 1) / cfg.warmup)
        for group in run.opt.param_groups:
            group["lr"] = cfg.lr * lr_scale
        run.opt.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(run.student.parameters(), 1.0)
        run.opt.step()
        with torch.no_grad():
            for pe, pm in zip(run.ema.parameters(), run.student.parameters(), strict=True):
                pe.lerp_(pm, 1 - cfg.ema)
        run.fake.train()
        fake_loss = [fake_step(run, teacher, x.detach(), gen) for _ in range(cfg.fake_updates)]
        run.step += 1
        run.elapsed = elapsed0 + time.time() - t0
        losses = {k: round(float(v.detach()), 4) for k, v in terms.items()}
        run.log.append({"step": run.step, "frames": frames, **losses, "fake": round(fake_loss[-1], 4)})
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
    ap = argparse.ArgumentParser(description="Distribution matching for the one-call student.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/dmd"), help="run folder (resumes)")
    ap.add_argument("--pairs-dir", type=Path, default=Path("runs/student"),
                    help="the distillation run whose cached pairs the regression uses")
    ap.add_argument("--init", type=Path, required=True,
                    help="the student to start from (a snapshot student_*.pt or a prior file that carries one)")
    ap.add_argument("--teacher", type=Path, default=None, help="the teacher prior (default assets/prior.pt)")
    ap.add_argument("--threads", type=int, default=1)
    for f in fields(DMDConfig):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = ap.parse_args(argv)
    cfg = replace(DMDConfig(), **{f.name: getattr(args, f.name) for f in fields(DMDConfig)})
    torch.set_num_threads(args.threads)
    log = run_logger(args.run_dir)
    teacher = attach_student(load_prior(args.teacher), args.init)
    log(f"config {json.dumps(asdict(cfg))} init {args.init}")
    train_dmd(args.run_dir, teacher, args.pairs_dir, cfg, log)


if __name__ == "__main__":
    main()
