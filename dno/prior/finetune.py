"""What the student's fine-tunes beyond regression share (`dno.prior.dmd`, `dno.prior.adversarial`).

A run holds the student, its EMA, a second network trained beside it (DMD's fake score, the critic)
and both optimisers; it resumes from `last.pt`. `fine_tune` is the step loop around a method's own
step (the pairs, the seeded batches, the EMA, the log, checkpoints and fp16 EMA snapshots that
`dno.prior.distill.attach_student` reads), and `cli` the command line both methods take.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from dno.prior.distill import (
    PairSet,
    attach_student,
    load_pairs,
    parse_run,
    student_step,
    validation_error,
)
from dno.prior.prior import Prior, load_prior, save_atomic, student_state

PARTS = ("student", "ema", "other", "opt", "opt_other")


@dataclass
class FineTuneRun:
    """The student, its EMA, the network trained beside it, their optimisers, the step and the log."""

    student: torch.nn.Module
    ema: torch.nn.Module
    other: torch.nn.Module
    opt: torch.optim.Optimizer
    opt_other: torch.optim.Optimizer
    config_key: str  # "dmd_config" or "adversarial_config": how snapshots say what made them
    step: int = 0
    elapsed: float = 0.0
    log: list | None = None

    def resume(self, ckpt: Path) -> FineTuneRun:
        """This run as ckpt left it, when ckpt exists."""
        self.log = self.log or []
        if ckpt.exists():
            state = torch.load(ckpt, map_location="cpu", weights_only=False)
            for name in PARTS:
                getattr(self, name).load_state_dict(state[name])
            self.step, self.elapsed, self.log = state["step"], state["elapsed"], state["log"]
        return self

    def save(self, ckpt: Path, cfg, student_t: int) -> None:
        save_atomic({**{n: getattr(self, n).state_dict() for n in PARTS}, "step": self.step, "elapsed": self.elapsed,
                     "log": self.log, self.config_key: asdict(cfg), "student_t": student_t}, ckpt)

    def snapshot(self, path: Path, cfg, student_t: int) -> None:
        torch.save({**student_state(self.ema, student_t), "step": self.step, self.config_key: asdict(cfg)}, path)

    def update_student(self, total: torch.Tensor, lr: float, ema: float) -> None:
        """One optimiser step of the student on the loss total (gradient clipped at 1), then its EMA."""
        student_step(self, total, lr, ema)


Step = Callable[[FineTuneRun, dict[int, PairSet], np.random.Generator, torch.Generator], dict[str, float]]


def fine_tune(run_dir: Path, teacher: Prior, pairs_dir: Path, cfg, log, run: FineTuneRun, step: Step) -> FineTuneRun:
    """Run `step(run, train_pairs, rng, gen)` (one update of both networks; returns its loss terms) from the
    run's step (resumed from run_dir/last.pt) to cfg.steps (or cfg.stop_at), with seeded batches, the
    held-out error at every checkpoint and an EMA snapshot every cfg.snapshot_every steps."""
    dcfg = cfg.distill()
    train_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks))
    val_pairs = load_pairs(pairs_dir, dcfg, range(dcfg.chunks - dcfg.val_chunks, dcfg.chunks))
    st = teacher.student_t
    run_dir.mkdir(parents=True, exist_ok=True)
    run.resume(run_dir / "last.pt")
    if run.step == 0:
        log(f"start: {json.dumps(validation_error(teacher, run.ema, val_pairs, dcfg))} (the initial student)")
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    t0, elapsed0, last_report = time.time(), run.elapsed, time.time()
    while run.step < end:
        rng = np.random.default_rng([cfg.seed, run.step])  # a resumed run draws the same batches
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        terms = step(run, train_pairs, rng, gen)
        run.step += 1
        run.elapsed = elapsed0 + time.time() - t0
        run.log.append({"step": run.step, **{k: round(v, 4) for k, v in terms.items()}})
        if run.step % cfg.save_every == 0 or run.step == end:
            run.log[-1] = {**run.log[-1], **validation_error(teacher, run.ema, val_pairs, dcfg),
                           "s_per_step": round((time.time() - last_report) / cfg.save_every, 2),
                           "elapsed_s": round(run.elapsed)}
            run.save(run_dir / "last.pt", cfg, st)
            log(json.dumps(run.log[-1]))
            last_report = time.time()
        if run.step % cfg.snapshot_every == 0 or run.step == end:
            run.snapshot(run_dir / f"student_{run.step:05d}.pt", cfg, st)
    return run


def cli(argv: list[str] | None, description: str, config_type: type, run_dir: str):
    """Parse a fine-tune's command line → (args, cfg, teacher with the --init student, log)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--run-dir", type=Path, default=Path(run_dir), help="run folder (resumes)")
    ap.add_argument("--pairs-dir", type=Path, default=Path("runs/student"),
                    help="the distillation run whose cached pairs the regression uses")
    ap.add_argument("--init", type=Path, required=True,
                    help="the student to start from (a snapshot student_*.pt or a prior file that carries one)")
    ap.add_argument("--teacher", type=Path, default=None, help="the teacher prior (default assets/prior.pt)")
    ap.add_argument("--threads", type=int, default=1)
    args, cfg, log = parse_run(ap, config_type, argv)
    teacher = attach_student(load_prior(args.teacher), args.init, refine_t=0)
    log(f"config {json.dumps(asdict(cfg))} init {args.init}")
    return args, cfg, teacher, log
