"""How well an import's latent fit reproduces a captured clip: the editor's 2-step chain vs the one-call student.

    python -m bench.import_fit --data DIR --clips 8 --student PATH --json OUT [--ckpt FILE] [--steps 150] [--rows ...]

Clips are bench.edit's (`bench.edit.load_clips`: 120-frame validation windows of DIR, seed 0). Each row
fits every clip's latent by DNO on dense targets of every joint, with the editor's import settings
(`editing.EditConfig`: fit_steps steps at lr 0.05, 10 warm-up steps, a stop at fit_tol_cm), from:
- chain: the editor's start (`editing.problems.fit_start`: the 2-step chain's DDIM inversion or a seeded
  normal latent, whichever decodes closer), decoded through the 2-step chain (`Settings.ddim_steps`);
- student: the inversion of the chain the student learned (`dno.optim.tasks.invert(student=True)`: the
  prior's 20-step sampling chain), decoded through the student's one call;
- student_editor_start: the editor's start (the 2-step chain's inversion or the normal latent, whichever
  the student decodes closer), decoded through the student's one call (what an import does today with
  `Settings.student` on).
Figures: MPJPE (cm, all joints and frames) of each clip after the start and after the fit, their
medians, the steps taken and the seconds per clip (the clips of a row fit as one batch). The machine's
load average is recorded beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bench.edit import load_clips
from dno.motion.skeleton import CM_PER_M
from dno.optim import tasks
from dno.prior.student_option import add_student_options, use_student
from editing import EditConfig, Settings
from editing.problems import fit_start


def mpjpe_cm(joints: np.ndarray, clips: np.ndarray) -> list[float]:
    """Per-clip mean joint error (cm) of joints against clips, both (n, F, 22, 3)."""
    return (np.linalg.norm(joints - clips, axis=-1).mean(axis=(1, 2)) * CM_PER_M).tolist()


def decode_joints(prior, z: torch.Tensor, student: bool, ddim_steps: int) -> np.ndarray:
    with torch.no_grad():
        return prior.to_joints(prior.decode(z, ddim_steps, student=student)).numpy()


def fit_row(prior, clips: np.ndarray, z0: torch.Tensor, student: bool, ddim_steps: int, cfg: EditConfig) -> dict:
    """The fit of clips (n, F, 22, 3) from latents z0 (n, F, 263): errors before and after, steps, time."""
    start = time.perf_counter()
    task = tasks.refinement(clips, steps=cfg.fit_steps, ddim_steps=ddim_steps, z_init=z0, lr=0.05,
                            warmup=min(10, cfg.fit_steps), tol=(cfg.fit_tol_cm / CM_PER_M) ** 2, student=student)
    result = tasks.solve(prior, task)
    seconds = time.perf_counter() - start
    before, after = mpjpe_cm(decode_joints(prior, z0, student, ddim_steps), clips), mpjpe_cm(result.joints, clips)
    return {"start_cm": before, "fit_cm": after, "start_median_cm": float(np.median(before)),
            "fit_median_cm": float(np.median(after)), "steps": int(result.steps),
            "seconds_per_clip": seconds / len(clips)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Import fit error: the 2-step chain vs the one-call student.")
    ap.add_argument("--data", type=Path, required=True, help="folder of takes (bench.edit's clips)")
    ap.add_argument("--clips", type=int, default=8)
    add_student_options(ap, "fit the student rows")
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    ap.add_argument("--steps", type=int, default=EditConfig().fit_steps, help="DNO fit steps (the editor's)")
    ap.add_argument("--rows", default="chain,student,student_editor_start", help="which fits to run (comma list)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.student is None:
        ap.error("--student is required: the student whose rows are fitted (a path, or alone: the prior file's own)")

    from dno.prior.prior import load_prior

    torch.set_num_threads(args.threads)
    prior = load_prior(args.ckpt)
    try:
        use_student(prior, args.student, args.student_refine_t, args.ckpt)
    except ValueError as e:
        ap.error(str(e))
    clips = load_clips(args.data, args.clips, 0)
    settings = Settings(edit=EditConfig(fit_steps=args.steps))
    def editor_start(student: bool) -> torch.Tensor:
        return torch.from_numpy(np.stack([fit_start(prior, c, replace(settings, student=student)) for c in clips]))

    starts = {"chain": (lambda: editor_start(False), False),
              "student": (lambda: tasks.invert(prior, clips, student=True), True),
              "student_editor_start": (lambda: editor_start(True), True)}
    rows, load = {}, [os.getloadavg()[0]]
    for name in args.rows.split(","):
        start, student = starts[name]
        rows[name] = fit_row(prior, clips, start(), student, settings.ddim_steps, settings.edit)
        load.append(os.getloadavg()[0])
    for name, row in rows.items():
        print(f"{name}: " + ", ".join(f"{k} {v:.3g}" for k, v in row.items() if not isinstance(v, list)), flush=True)
    result = {"rows": rows, "config": {"data": str(args.data), "clips": args.clips, "student": str(args.student),
                                       "ckpt": str(args.ckpt or "assets/prior.pt"), "fit_steps": args.steps,
                                       "ddim_steps": settings.ddim_steps, "threads": args.threads,
                                       "load_avg_1min": load}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
