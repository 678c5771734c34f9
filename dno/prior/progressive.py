"""Progressive distillation of the prior's sampler: `python -m dno.prior.progressive --run-dir runs/pd`.

Salimans & Ho 2022. The teacher is the prior's own deterministic chain (20 DDIM steps, timestep shift 2:
the sampler's). Each stage trains a student, initialised from the stage before, whose one DDIM step
from t_a to t_b lands where the stage before's steps between them land (two, or three), so each stage
shortens the chain: 20 → 10 → 5 → 2 (→ 1). Unlike `dno.prior.distill`'s one-call regression onto the
sampler's output, every stage only has to learn a short stretch of the chain, and the last stage's
student is called at each step of its own short chain (`Prior.student_steps`): DNO would back-propagate
through 2 calls of a chain meant to sample like the 20-step one. Measured (assets/MODEL_CARD.md, "Progressive
distillation"): with 600 steps a stage, n calls sample like about 2n of the teacher's steps, and the 2-call
chain is behind `dno.prior.distill`'s student with one teacher call after it.

The inputs x_a are training windows noised to t_a (`q_sample`), as in the paper; the target of a step
is the x0 that DDIM turns into the teacher's x_b, and for a chain's last step the teacher's own x0.
Everything resumes from the run folder (`last.pt`; each finished stage is `stage_K.pt`, an fp16 snapshot
`dno.prior.distill.attach_student` reads).
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from dno.prior.data import CACHE, Takes, draw_windows, load_takes
from dno.prior.diffusion import ALPHA_BAR, ddim_sample, ddim_step, ddim_timesteps, q_sample
from dno.prior.distill import (
    UNITS,
    LossWeights,
    StudentRun,
    contact_still,
    latents,
    parse_run,
    student_step,
)
from dno.prior.model import Denoiser
from dno.prior.prior import Prior, denoiser_of, load_prior, save_atomic, student_state
from dno.prior.train import joint_terms

VAL_SEED = 2 * 10**6  # the held-out latents: never bench.prior's or dno.prior.distill's seeds


@dataclass(frozen=True)
class ProgressiveConfig(LossWeights):
    """Settings of one progressive distillation (defaults: the recipe in assets/MODEL_CARD.md)."""

    teacher_steps: int = 20  # the sampler's chain
    teacher_shift: float = 2.0
    chains: tuple[int, ...] = (10, 5, 2)  # each stage's chain length: 20 → 10 → 5 → 2 calls
    steps: int = 600  # training steps per stage
    stop_at: int = 0  # > 0: stop this run at that step of the stage in progress (it resumes from there)
    batch: int = 24
    lengths: tuple[int, ...] = (120, 160, 196, 80)  # a batch's window length, drawn from these
    lr: float = 3e-5
    warmup: int = 20
    ema: float = 0.995
    snr_cap: float = 5.0  # a step's x0 loss weighs max(1, min(SNR(t_a), snr_cap)) (truncated SNR)
    save_every: int = 25
    val: int = 32  # held-out latents: the chain's distance to the teacher's
    val_frames: int = 120
    seed: int = 0
    # the loss terms (LossWeights) weigh the output of each chain's last step
    w_pos: float = 0.1
    w_contact_still: float = 0.0

    def __post_init__(self):
        lengths = (self.teacher_steps, *self.chains)
        if any(b < 1 or b >= a for a, b in zip(lengths, lengths[1:], strict=False)):
            raise ValueError(f"--chains must shorten the {self.teacher_steps}-step chain at every stage, got "
                             f"{' → '.join(map(str, lengths))}")


def stage_timesteps(cfg: ProgressiveConfig, stage: int) -> list[int]:
    """The chain of stage `stage` (0: the teacher's): cfg.chains[stage - 1] of the stage before's steps,
    evenly picked (20 → 10 → 5 → 2: [999, 763] of the 20-step shift-2 chain)."""
    steps = ddim_timesteps(cfg.teacher_steps, shift=cfg.teacher_shift)
    for n in cfg.chains[:stage]:
        steps = [steps[i * len(steps) // n] for i in range(n)]
    return steps


def step_target(teacher, x_a: torch.Tensor, seg: int, coarse: list[int], fine: list[int]) -> torch.Tensor:
    """The x0 target (B, F, D) of the student's step `seg` of its chain `coarse` from x_a (B, F, D): the
    teacher's chain `fine` runs from coarse[seg] to coarse[seg + 1]; the student's x0, moved there by DDIM,
    must land where it lands (the implied x0), and on the last step it is the teacher's own output."""
    ab = ALPHA_BAR
    ja = fine.index(coarse[seg])
    jb = fine.index(coarse[seg + 1]) if seg + 1 < len(coarse) else len(fine)
    x = x_a
    with torch.no_grad():
        for j in range(ja, jb):
            x0 = teacher(x, torch.full((len(x),), fine[j], dtype=torch.long))
            if j + 1 == len(fine):
                return x0
            x = ddim_step(x, x0, ab[fine[j]], ab[fine[j + 1]])
        ab_a, ab_b = ab[coarse[seg]], ab[coarse[seg + 1]]
        c = ((1 - ab_b) / (1 - ab_a)).sqrt()
        return (x - c * x_a) / (ab_b.sqrt() - c * ab_a.sqrt())


def lr_at(step: int, cfg: ProgressiveConfig) -> float:
    """Linear warm-up, then cosine decay to 0.1x over the stage's cfg.steps."""
    warm = min(1.0, (step + 1) / cfg.warmup)
    return cfg.lr * warm * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(step / cfg.steps, 1.0))))


def segment_weight(t_a: int, cap: float) -> float:
    """The truncated-SNR weight of an x0 loss at step t_a: max(1, min(SNR, cap))."""
    ab = float(ALPHA_BAR[t_a])
    return min(max(ab / (1 - ab), 1.0), cap)


@dataclass
class StageRun(StudentRun):
    """What `last.pt` holds: a distillation run's parts (the student, its EMA, optimiser, step, log) and its stage."""

    stage: int = 1
    config_key = "progressive_config"

    @staticmethod
    def fresh(stage: int, init: Denoiser, cfg: ProgressiveConfig) -> StageRun:
        student = copy.deepcopy(init).train().requires_grad_(True)
        ema = copy.deepcopy(init).eval().requires_grad_(False)
        opt = torch.optim.Adam(student.parameters(), lr=cfg.lr)
        return StageRun(student, ema, opt, log=[], stage=stage)

    def save(self, path: Path, cfg: ProgressiveConfig) -> None:
        super().save(path, cfg, stage=self.stage)


def stage_path(run_dir: Path, stage: int) -> Path:
    return run_dir / f"stage_{stage}.pt"


def stage_model(run_dir: Path, prior: Prior, stage: int) -> Denoiser:
    """The denoiser of a finished stage (0: the prior's own)."""
    if stage == 0:
        return prior.model
    state = torch.load(stage_path(run_dir, stage), map_location="cpu", weights_only=False)
    return denoiser_of(state["student_config"], state["student"])


def validation(prior: Prior, student: Denoiser, cfg: ProgressiveConfig, stage: int, reference: torch.Tensor) -> dict:
    """The stage's chain on the held-out latents against the teacher's: joints (cm) and features."""
    z = latents(VAL_SEED, cfg.val, cfg.val_frames)
    with torch.no_grad():
        out = ddim_sample(student, z, stage_timesteps(cfg, stage))
        dist = (prior.to_joints(out) - prior.to_joints(reference)).norm(dim=-1).mean()
    return {"val_joint_cm": round(float(dist) * 100, 3), "val_feat": round(float((out - reference).square().mean()), 5)}


def train_stage(run_dir: Path, prior: Prior, run: StageRun, cfg: ProgressiveConfig, takes: Takes,
                reference: torch.Tensor, log) -> bool:
    """Train run's stage to cfg.steps (or stop_at), saving `last.pt`, then write `stage_K.pt`; whether it finished."""
    teacher = stage_model(run_dir, prior, run.stage - 1)
    fine, coarse = stage_timesteps(cfg, run.stage - 1), stage_timesteps(cfg, run.stage)
    t0, elapsed0, last_report = time.time(), run.elapsed, time.time()
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    take_lengths = takes.lengths()
    while run.step < end:
        rng = np.random.default_rng([cfg.seed, run.stage, run.step])  # a resumed run draws the same batches
        length = int(rng.choice(cfg.lengths))
        feats, _ = draw_windows(takes.features, take_lengths, cfg.batch, length, rng)
        x0 = prior.normalize(torch.from_numpy(feats).float())
        seg = int(rng.integers(0, len(coarse)))
        t_a = torch.full((cfg.batch,), coarse[seg], dtype=torch.long)
        noise = torch.from_numpy(rng.standard_normal(x0.shape).astype(np.float32))
        x_a = q_sample(x0, t_a, noise)
        target = step_target(teacher, x_a, seg, coarse, fine)
        last = seg + 1 == len(coarse)
        pred = run.student(x_a, t_a)
        terms = {"feat": segment_weight(coarse[seg], cfg.snr_cap) * (pred - target).square().mean()}
        if last:  # the chain's output: the prior's geometric terms too
            geo, vel = joint_terms(prior, pred, target, cfg, UNITS)
            terms.update(geo)
            if cfg.w_contact_still > 0:
                terms["contact_still"] = cfg.w_contact_still * contact_still(prior, pred, vel)
        total = sum(terms.values())
        student_step(run, total, lr_at(run.step, cfg), cfg.ema)  # the EMA starts at the stage before's: no warm-up
        run.step += 1
        run.elapsed = elapsed0 + time.time() - t0
        run.log.append({"stage": run.stage, "step": run.step, "frames": length, "t": coarse[seg],
                        "total": round(float(total.detach()), 4),
                        **{k: round(float(v.detach()), 4) for k, v in terms.items()}})
        if run.step % cfg.save_every == 0 or run.step == end:
            pace = (time.time() - last_report) / cfg.save_every
            row = {**run.log[-1], **validation(prior, run.ema, cfg, run.stage, reference),
                   "s_per_step": round(pace, 2), "elapsed_s": round(run.elapsed)}
            run.log[-1] = row
            run.save(run_dir / "last.pt", cfg)
            log(json.dumps(row))
            last_report = time.time()
    if run.step < cfg.steps:
        return False
    steps = stage_timesteps(cfg, run.stage)
    snapshot = {**student_state(run.ema, steps[0], steps=tuple(steps)), "step": run.step, "stage": run.stage,
                "train_seconds": round(run.elapsed, 1), "progressive_config": asdict(cfg)}
    save_atomic(snapshot, stage_path(run_dir, run.stage))
    log(f"stage {run.stage} done: {len(steps)} calls at {steps}, {run.elapsed:.0f} s")
    return True


def distill(run_dir: Path, prior: Prior, cfg: ProgressiveConfig, takes: Takes, log) -> None:
    """Every stage not yet finished on windows of `takes`, resuming `last.pt` when it holds the stage in progress."""
    z = latents(VAL_SEED, cfg.val, cfg.val_frames)
    with torch.no_grad():
        reference = ddim_sample(prior.model, z, stage_timesteps(cfg, 0))
    for stage in range(1, len(cfg.chains) + 1):
        if stage_path(run_dir, stage).exists():
            continue
        ckpt = run_dir / "last.pt"
        run = StageRun.fresh(stage, stage_model(run_dir, prior, stage - 1), cfg)
        if ckpt.exists():
            state = torch.load(ckpt, map_location="cpu", weights_only=False)
            if state["stage"] == stage:
                run.resume(state)
        if run.step == 0:
            log(f"stage {stage} start: {json.dumps(validation(prior, run.ema, cfg, stage, reference))}")
        if not train_stage(run_dir, prior, run, cfg, takes, reference, log):
            return


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Progressively distil a prior's sampler into a short chain.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/pd"), help="run folder (resumes)")
    ap.add_argument("--teacher", type=Path, default=None, help="the teacher prior (default assets/prior.pt)")
    ap.add_argument("--cache", type=Path, default=CACHE, help="the training windows (dno.prior.data's cache)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args, cfg, log = parse_run(ap, ProgressiveConfig, argv)
    log(f"config {json.dumps(asdict(cfg))}")
    distill(args.run_dir, load_prior(args.teacher), cfg, load_takes("train", args.cache), log)


if __name__ == "__main__":
    main()
