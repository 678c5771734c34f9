"""Speed of DNO: ms per step, steps to converge per task, and what reaches a 2 cm drag fastest.

    python -m bench.dno --json OUT [--ckpt FILE] [--data DIR] [--clips N] [--ddim-steps K]
                        [--student PATH [--student-refine-t T]]

- ms_per_step: median wall time of one DNO step (decode through the DDIM chain, criterion,
  backward, normalised Adam) at 120 frames, batch 1, 2 threads, for the shipped prior at its own
  DDIM steps; ms_per_step_by_ddim at 1/2/4/10 steps (and on 1 thread); reference_ms_per_step for the paper's
  configuration (an MDM-size denoiser: 8 layers, width 512, ff 1024, 4 heads; 10 DDIM steps;
  random weights, since only the time matters) measured in the same run.
- steps_to_converge per task on N validation clips: the first step whose stop error (RMS, cm) is
  within the task's tolerance (drag, path, in-betweening) or, for dense tasks, where the loss
  first comes within 5% of its final value.
- drag_sweep: single-joint drags (right wrist, 15 cm, middle frame, with content preservation)
  from prior samples, for lr × warm-up × DDIM steps: median / p95 steps and seconds to 2 cm and
  the time of the first step. Other jobs on the 2 cores inflate every time; load_avg says how much.
- student (with --student): DNO through the one-call student against the 4- and 2-step chains, in the
  same run (bench.dno_student).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from dno.evaluation import metrics
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES
from dno.optim import tasks
from dno.optim.criteria import CONTENT_MARGIN, JointTarget, RootPath
from dno.optim.optimize import DNO, DNOConfig
from dno.prior.model import Denoiser, ModelConfig
from dno.prior.prior import Prior, load_prior
from dno.prior.student_option import add_student_options, use_student

REFERENCE = ModelConfig(width=512, layers=8, heads=4, ff=1024, dropout=0.0, max_frames=196)
FRAMES = 120
DRAG_CM = 15.0
WRIST = JOINT_NAMES.index("right_wrist")


def ms_per_step(prior: Prior, ddim_steps: int, frames: int = FRAMES, warmup: int = 3, iters: int = 10,
                student: bool = False) -> float:
    """Median ms of one DNO step on a single-joint target, batch 1 (through the prior's student chain when student)."""
    z = tasks.random_latent(1, frames, 0)
    crit = JointTarget.at(frames, [(frames // 2, WRIST, (0.3, 1.5, 0.3))])
    dno = DNO(prior, crit, z, DNOConfig(steps=10_000, warmup=0, ddim_steps=ddim_steps, student=student))
    times = []
    for i in range(warmup + iters):
        start = time.perf_counter()
        dno.step()
        if i >= warmup:
            times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def reference_prior(shipped: Prior) -> Prior:
    torch.manual_seed(0)
    model = Denoiser(REFERENCE).eval().requires_grad_(False)
    return Prior(model, shipped.mean, shipped.std, shipped.offsets, [], [], ddim_steps=10)


def drag_problem(prior: Prior, seed: int, ddim_steps: int) -> tuple[torch.Tensor, JointTarget, list[int]]:
    """A prior sample's latent, a 15 cm right-wrist target at the middle frame, and that frame."""
    z = tasks.random_latent(1, FRAMES, 100 + seed)
    with torch.no_grad():
        joints = prior.to_joints(prior.decode(z, ddim_steps)).numpy()
    d = np.random.default_rng(seed).normal(size=3)
    f = FRAMES // 2
    step = DRAG_CM / CM_PER_M * d / np.linalg.norm(d)
    target = JointTarget.at(FRAMES, [(f, WRIST, tuple(joints[0, f, WRIST] + step))])
    return z, target, [f]


def one_drag(prior: Prior, seed: int, ddim_steps: int, lr: float, warmup: int, max_steps: int = 300) -> dict:
    """Steps and seconds until the wrist is within 2 cm of its target (or max_steps), first-step ms."""
    z, target, frames = drag_problem(prior, seed, ddim_steps)
    task = tasks.edit(prior, z, target, frames, steps=max_steps, ddim_steps=ddim_steps, lr=lr, warmup=warmup,
                      tol=0.02**2)
    dno = DNO(prior, task.criterion, task.z_init, task.cfg, z_start=task.z_start, stop=task.stop)
    stamps: list[float] = []
    start = time.perf_counter()
    res = dno.run(lambda info: stamps.append(time.perf_counter()))
    err = float(np.sqrt(target.loss(torch.as_tensor(res.joints), None).item())) * CM_PER_M
    before = task.criterion.terms[1].reference  # (1, F, 22, 3): the content term's reference, the motion before
    content, drift = metrics.content_displacement_cm(res.joints, before, frames, CONTENT_MARGIN)
    return {"steps": res.steps, "seconds": stamps[-1] - start, "first_ms": (stamps[0] - start) * 1e3,
            "converged": res.reason == "tol", "error_cm": err, "content_cm": content,
            "root_drift_cm": drift}


def drag_sweep(prior: Prior, drags: int, grid: list[tuple[int, float, int]], max_steps: int = 150) -> list[dict]:
    """One row per (DDIM steps, lr, warm-up): medians over `drags` seeded drags (Adam, schedule = max_steps)."""
    out = []
    for ddim_steps, lr, warmup in grid:
        runs = [one_drag(prior, seed, ddim_steps, lr, warmup, max_steps) for seed in range(drags)]
        secs = [r["seconds"] for r in runs]
        row = {"ddim_steps": ddim_steps, "lr": lr, "warmup": warmup, "runs": len(runs),
               "converged": sum(r["converged"] for r in runs),
               "median_steps": float(np.median([r["steps"] for r in runs])), "median_s": float(np.median(secs)),
               "p95_s": float(np.percentile(secs, 95)),
               "first_update_ms": float(np.median([r["first_ms"] for r in runs])),
               "median_error_cm": float(np.median([r["error_cm"] for r in runs])),
               "median_content_cm": float(np.median([r["content_cm"] for r in runs])),
               "median_root_drift_cm": float(np.median([r["root_drift_cm"] for r in runs]))}
        print(row, flush=True)
        out.append(row)
    return out


def first_within(values: list[float], tol: float) -> int | None:
    """1-based index of the first value ≤ tol (None: never)."""
    hit = [i for i, v in enumerate(values) if v <= tol]
    return hit[0] + 1 if hit else None


def recorded(prior: Prior, task: tasks.Task) -> tuple[list[float], list[float], np.ndarray]:
    """Run a task; per step (mean criterion, mean RMS stop error in cm), and the result's joints (B, F, 22, 3)."""
    crit, stop = [], []

    def record(info):
        crit.append(float(info.terms["criterion"].mean()))
        if info.stop_loss is not None:
            stop.append(float(np.sqrt(np.maximum(info.stop_loss, 0)).mean() * CM_PER_M))

    return crit, stop, tasks.solve(prior, task, record).joints


def noisy_clips(clips: np.ndarray) -> np.ndarray:
    """The refinement input: clips (B, F, 22, 3) plus seeded Gaussian noise of 5 cm per coordinate."""
    return clips + np.random.default_rng(0).normal(0, 0.05, clips.shape).astype(np.float32)


def steps_to_converge(prior: Prior, clips: np.ndarray, ddim_steps: int) -> dict:
    """Per task (paper step counts): steps to the tolerance (RMS cm) or to within 5% of the final loss."""
    out = {}
    noisy = noisy_clips(clips)
    frames = clips.shape[1]
    for name, task in {"refinement": tasks.paper_refinement(noisy, ddim_steps=ddim_steps),
                       "completion6": tasks.completion(clips, 6, ddim_steps=ddim_steps)}.items():
        crit, _, _ = recorded(prior, task)
        out[name] = {"steps": first_within(crit, crit[-1] * 1.05), "of": len(crit), "rule": "within 5% of final"}
        print(name, out[name], flush=True)
    inb = tasks.inbetween(clips[:, 0], clips[:, -1], frames, ddim_steps=ddim_steps)
    _, stop, _ = recorded(prior, inb)
    out["inbetween"] = {"steps": first_within(stop, 3.0), "of": len(stop), "rule": "RMS key-pose error <= 3 cm"}
    z = tasks.random_latent(1, frames, 7)
    with torch.no_grad():
        joints = prior.to_joints(prior.decode(z, ddim_steps)).numpy()
    f = frames // 2
    path = RootPath(np.array([f]), joints[:, [f], 0][:, :, [0, 2]] + 0.3)
    _, stop, _ = recorded(prior, tasks.edit(prior, z, path, [f], ddim_steps=ddim_steps))
    out["path_edit"] = {"steps": first_within(stop, 2.0), "of": len(stop), "rule": "pelvis within 2 cm"}
    _, stop, _ = recorded(prior, tasks.edit(prior, *drag_problem(prior, 0, ddim_steps), ddim_steps=ddim_steps))
    out["joint_edit"] = {"steps": first_within(stop, 2.0), "of": len(stop), "rule": "wrist within 2 cm"}
    for k in ("inbetween", "path_edit", "joint_edit"):
        print(k, out[k], flush=True)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="DNO speed: ms per step, steps to converge, drag sweep.")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "mocap" / "bandai")
    ap.add_argument("--clips", type=int, default=4, help="validation clips for steps to converge")
    ap.add_argument("--drags", type=int, default=4, help="drags per sweep setting")
    ap.add_argument("--max-steps", type=int, default=150, help="sweep: give up on a drag after this many steps")
    ap.add_argument("--ddim-steps", type=int, default=None, help="shipped DDIM steps (default: the prior's)")
    ap.add_argument("--skip", default="",
                    help="comma list of sections to skip: converge,sweep (with --student also student_converge)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (the timing also reports 1)")
    add_student_options(ap, "also time DNO steps and converge refinement and in-betweening (bench.dno_student)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    prior = load_prior(args.ckpt)
    try:
        student = use_student(prior, args.student, args.student_refine_t, args.ckpt, args.student_encoder)
    except ValueError as e:
        ap.error(str(e))
    k = args.ddim_steps or prior.ddim_steps
    result = {"config": {"ckpt": str(args.ckpt or "assets/prior.pt"), "ddim_steps": k, "frames": FRAMES,
                         "model": prior.model.cfg.to_dict(), "reference_model": REFERENCE.to_dict()}}
    if student:
        result["config"].update(student=args.student, student_timesteps=prior.student_timesteps())
    result["ms_per_step"] = ms_per_step(prior, k)
    result["reference_ms_per_step"] = ms_per_step(reference_prior(prior), 10)
    result["speedup"] = result["reference_ms_per_step"] / result["ms_per_step"]
    result["ms_per_step_by_ddim"] = {str(n): ms_per_step(prior, n) for n in (1, 2, 4, 10)}
    torch.set_num_threads(1)  # other jobs on the cores make 2 threads wait on each other; compare
    result["ms_per_step_by_ddim_1_thread"] = {str(n): ms_per_step(prior, n) for n in (1, 2, 4, 10)}
    torch.set_num_threads(args.threads)
    result["load_avg_1min_at_timing"] = os.getloadavg()[0]
    print({k2: result[k2] for k2 in ("ms_per_step", "reference_ms_per_step", "ms_per_step_by_ddim")}, flush=True)
    skip = set(args.skip.split(","))
    if student:
        from bench import dno_student

        result["student"] = {"ms_per_step": dno_student.student_speed(prior)}
        print(result["student"], flush=True)
    if "converge" not in skip or (student and "student_converge" not in skip):
        from dno.evaluation.evaluate import load_clips

        clips, _ = load_clips(args.data, FRAMES, args.clips, 0)
    if student and "student_converge" not in skip:
        result["student"]["steps_to_converge"] = dno_student.student_converge(prior, clips)
    if "converge" not in skip:
        result["steps_to_converge"] = steps_to_converge(prior, clips, k)
    if "sweep" not in skip:
        grid = [(n, lr, w) for n in (1, 2, 4) for lr, w in ((0.05, 50), (0.02, 10), (0.05, 10), (0.1, 0))]
        result["drag_sweep"] = drag_sweep(prior, args.drags, grid, args.max_steps)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
