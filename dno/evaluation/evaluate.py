"""Evaluate DNO and the baselines on the paper's tasks, on validation clips read from BVH.

    python -m dno.evaluation.evaluate --task {refinement,completion,inbetween,blend,edit} [--joints 6|8|10]
        [--noise 0.05] --methods dno,lgd,sdedit,raw,smooth,noprior --data DIR [--eval DIR ...] --clips N --seed S
        --json OUT [--ckpt FILE] [--ddim-steps K] [--steps N] [--lr LR] [--warmup W]
        [--student PATH [--student-refine-t T]]

Clips are `--frames`-frame windows of the validation takes of DIR (`dno.prior.data.split_files`), through
the project's take readers; with `--eval DIR2 [DIR3 ...]`, windows of every take of those folders (motion
the prior never saw: ../shared/mocap/cmu, hdm05). Columns (the paper's): MPJPE (cm) on the observed
joints against the ground truth (refinement: the clean clip; completion: the observed joints;
in-betweening: the key poses; blending: the targets outside the transition window; edit: all joints
against the motion before the edit), FID_k against the training windows (with --eval: against every
window of the held-out folders), normalised by the training windows, foot skating ratio, jitter (m/s³).
Edit adds objective_cm (distance at the edit target) and content_cm (root-relative joint
displacement at frames more than CONTENT_MARGIN from the edit). mpjpe_local_cm is MPJPE with each frame's
pelvis xz removed: the pose error without the drift of the root path, which the representation
integrates from per-frame velocities. "real" is the ground-truth clips themselves.
A method that does not apply to a task (e.g. SDEdit without a full input motion) is left out.
"dnofoot" (not in the paper) is DNO with `FootSkating + Grounded` (weight --foot-weight each) added
to the criterion: no sliding foot in contact, and some foot on the floor (not hovering) at every frame.
"dnogn" (not in the paper) is DNO followed by --gn-iterations Gauss-Newton steps on the task's point
constraints (key poses, sparse joint targets; `dno.optim.tasks.polish`), where it has any.
"refine" (refinement only) is `tasks.refinement` with its own defaults, the configuration the editor and the
API use: foot terms and Jerk, through the prior's student when it has one (or the chain --ddim-steps names,
or --student's), then smooth offsets back onto the input (`dno.optim.offsets`); --steps and --jerk apply.
With --student the DNO methods (DNO_METHODS; the edit task's latent fit too) decode and optimise
through the prior's one-call student chain (`Prior.student_timesteps`) instead of the DDIM chain; the
baselines keep the chain. seconds_per_clip is each method's wall time per clip.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dno.evaluation import metrics
from dno.motion.placement import ground_relative
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES, NUM_JOINTS, fk
from dno.optim import baselines, tasks
from dno.optim.criteria import CONTENT_MARGIN, Criterion, FootSkating, Grounded, JointTarget, RootPath
from dno.optim.optimize import DNOResult
from dno.prior.data import cached_windows, list_held_out, train_val_takes
from dno.prior.student_option import add_student_options, use_student

TASKS = ("refinement", "completion", "inbetween", "blend", "edit")
DNO_METHODS = ("dno", "dnofoot", "dnogn")  # the methods that optimise a latent (through the student with --student)
METHODS = (*DNO_METHODS, "refine", "lgd", "sdedit", "raw", "smooth", "noprior")


@dataclass(frozen=True)
class Problem:
    """Inputs of one task on a batch of clips: a Task per clip batch plus what the methods need."""

    task: tasks.Task
    truth: np.ndarray  # (B, F, 22, 3) what MPJPE compares with
    observed: np.ndarray  # (B, F, 22) bool, where MPJPE is measured
    raw: np.ndarray | None  # the input motion (B, F, 22, 3) if the task has a whole one
    edit: Criterion | None = None  # the edit target alone (edit task)
    edit_frames: tuple[int, ...] = ()


def load_clips(data: Path, frames: int, n: int, seed: int, held_out: list[Path] | None = None,
               takes: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """(n validation clips (n, frames, 22, 3), training windows (M, frames, 22, 3) for FID). held_out:
    folders whose every take (matching the globs `takes`, if any) gives the clips instead of DIR's
    validation split."""
    train, val_takes, where = train_val_takes(data, held_out, takes)
    val = cached_windows(val_takes, frames, 10)
    if len(val) < n:
        raise ValueError(f"only {len(val)} validation windows of {frames} frames in {where}; lower --clips")
    idx = np.sort(np.random.default_rng(seed).choice(len(val), n, replace=False))
    return val[idx], cached_windows(train, frames, 10)


@dataclass(frozen=True)
class FidReference:
    """What FID_k compares with: kinetic features (M, 66) of the reference windows and (T, 66) of the
    training windows, whose mean and std normalise every set."""

    reference: np.ndarray
    stats: np.ndarray

    def fid_k(self, joints: np.ndarray) -> float:
        """FID_k of windows (N, F, 22, 3) against the reference."""
        return metrics.fid(metrics.kinetic_features(joints), self.reference, self.stats)


def fid_reference(training: np.ndarray, args) -> FidReference:
    """The training windows (M, F, 22, 3), or with --eval every window of the held-out folders,
    normalised by the training windows either way."""
    train_k = metrics.kinetic_features(training)
    if not args.eval:
        return FidReference(train_k, train_k)
    held_out = cached_windows(list_held_out(args.eval, args.eval_takes), args.frames, 10)
    return FidReference(metrics.kinetic_features(held_out), train_k)


def _edit_target(clip: np.ndarray, i: int, rng: np.random.Generator) -> tuple[Criterion, int]:
    """Alternately a right-wrist drag (15 cm, random direction) and a pelvis path move (30 cm in xz)
    at the middle frame of clip (F, 22, 3)."""
    f, wrist = len(clip) // 2, JOINT_NAMES.index("right_wrist")
    if i % 2 == 0:
        d = rng.normal(size=3)
        return JointTarget.at(len(clip), [(f, wrist, tuple(clip[f, wrist] + 0.15 * d / np.linalg.norm(d)))]), f
    a = rng.uniform(0, 2 * np.pi)
    return RootPath(np.array([f]), clip[[f], 0][:, [0, 2]] + 0.3 * np.array([[np.cos(a), np.sin(a)]])), f


def build(prior, name: str, clips: np.ndarray, args, offset: int) -> Problem:
    """The Problem of task `name` for clips (B, F, 22, 3); `offset` seeds per batch."""
    seed = args.seed * 1000 + offset
    kw = {"ddim_steps": args.ddim_steps, "seed": seed, **args.dno}
    jerk = {} if args.jerk is None else {"jerk": args.jerk}  # else the task's default
    b, f = clips.shape[:2]
    if name == "refinement":
        noisy = clips + np.random.default_rng(seed).normal(0, args.noise, clips.shape).astype(np.float32)
        t = tasks.paper_refinement(noisy, **jerk, **kw)
        return Problem(t, clips, t.observed, noisy)
    if name == "completion":
        t = tasks.completion(clips, args.joints, **kw)
        return Problem(t, clips, t.observed, None)
    if name == "inbetween":
        t = tasks.inbetween(clips[:, 0], clips[:, -1], f, **jerk, **kw)
        return Problem(t, clips, t.observed, None)
    if name == "blend":
        half = f // 2
        t, target = tasks.blend(clips[:, :half], np.roll(clips, 1, axis=0)[:, :half], **jerk, **kw)
        return Problem(t, target, t.observed, target)
    fit = tasks.fit_latent(prior, clips, args.ddim_steps, steps=args.fit_steps, student=args.dno.get("student", False))
    print(f"edit: fitted latents to {b} clips, MPJPE {fit.inversion_cm.mean():.2f} cm (inversion) → "
          f"{fit.fit_cm.mean():.2f} cm (DNO fit)", flush=True)
    rng = np.random.default_rng(seed)
    targets = [_edit_target(c, offset + i, rng) for i, c in enumerate(fit.joints)]
    if b != 1:
        raise ValueError("the edit task runs one clip per batch; use --batch 1")
    (crit, frame), = targets
    kw.pop("seed")
    t = tasks.edit(prior, fit.z, crit, [frame], tol=(args.edit_tol_cm / CM_PER_M) ** 2, **kw)
    return Problem(t, fit.joints, np.ones((b, f, NUM_JOINTS), bool), fit.joints, crit, (frame,))


def rest_pose(offsets: np.ndarray) -> np.ndarray:
    """Joints (22, 3) of the skeleton with identity rotations, pelvis at the origin."""
    return fk(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.zeros(3), offsets)


def initial_guess(p: Problem, offsets: np.ndarray) -> np.ndarray:
    """A whole motion for the no-prior baseline: the input, else observed joints where known and
    the rest pose at the pelvis (completion) or a linear blend of the key poses (in-betweening)."""
    if p.raw is not None:
        return p.raw.copy()
    if p.task.name == "inbetween":
        w = np.linspace(0, 1, p.truth.shape[1])[None, :, None, None]
        return ((1 - w) * p.truth[:, :1] + w * p.truth[:, -1:]).astype(np.float32)
    guess = p.truth[:, :, :1] + rest_pose(offsets)[None, None].astype(np.float32)
    return np.where(p.observed[..., None], p.truth, guess).astype(np.float32)


def run_method(prior, method: str, p: Problem, args) -> dict[str, np.ndarray]:
    """Joints (B, F, 22, 3) per row name (SDEdit gives one row per start step)."""
    crit, name = p.task.criterion, p.task.name
    to_joints = lambda x: prior.to_joints(x).numpy()  # noqa: E731
    if method == "refine":
        if name != "refinement":
            return {}
        res = _refine(prior, p, args)  # and, as "refine_dno", its DNO result before the offsets
        return {"refine": res.joints, "refine_dno": res.joints - res.offsets}
    if method in DNO_METHODS:
        task = p.task
        if method == "dnofoot":  # not in the paper: DNO with a foot-contact term added to the criterion
            feet = FootSkating(weight=args.foot_weight) + Grounded(weight=args.foot_weight)
            task = replace(task, criterion=task.criterion + feet)
        res = _solve(prior, task, f"{method} {name}")
        if method == "dnogn":  # not in the paper: then Gauss-Newton steps on the point constraints
            res = tasks.polish(prior, task, res, args.gn_iterations)
        return {method: res.joints}
    if method == "lgd":
        z = p.task.z_init
        return {"lgd": to_joints(baselines.loss_guided(prior, crit, z, args.ddim_steps, args.lgd_scale,
                                                       args.lgd_iters, normalize=not args.lgd_plain))}
    if method == "sdedit":
        if p.raw is None or name == "edit":
            return {}
        return {f"sdedit@{t}": to_joints(baselines.sdedit(prior, p.raw, t, args.ddim_steps, args.seed))
                for t in args.sdedit_t}
    if method == "raw":
        return {} if p.raw is None else {"raw": p.raw}
    if method == "smooth":
        return {} if p.raw is None or name == "edit" else {"smooth": baselines.smooth(p.raw, args.sigma)}
    if method == "noprior":
        if name == "edit":
            return {}
        lengths = np.linalg.norm(prior.offsets, axis=-1)
        return {"noprior": baselines.no_prior(crit, initial_guess(p, prior.offsets), lengths)}
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def _refine(prior, p: Problem, args) -> DNOResult:
    """tasks.refinement's own configuration on the problem's noisy input, with the chain, steps and Jerk weight
    the command line gives (else the task's defaults; without a student, the prior's own DDIM steps)."""
    kw = {"seed": p.task.cfg.seed, "ddim_steps": args.ddim_steps,
          **({"jerk": args.jerk} if args.jerk is not None else {}), **({"steps": args.steps} if args.steps else {})}
    if args.dno.get("student"):
        kw["student"] = True
    elif args.chain_given:
        kw["student"] = False  # else the task's default: the prior's student if it has one
    return _solve(prior, tasks.refinement(p.raw, **kw), "refine")


def _solve(prior, task: tasks.Task, desc: str) -> DNOResult:
    """tasks.solve with a progress bar of the task's steps."""
    with tqdm(total=task.cfg.steps, desc=desc, unit="step", leave=False) as bar:
        return tasks.solve(prior, task, lambda info: bar.update(1))


def edit_figures(p: Problem, joints: np.ndarray) -> dict[str, float]:
    """objective_cm (distance at the target, on its axes) and content_cm (root-relative displacement
    of all joints at frames more than CONTENT_MARGIN from the edit), for one edited clip."""
    j = torch.as_tensor(joints)
    objective = float(np.sqrt(p.edit.loss(j, None).item() / p.edit.weight)) * CM_PER_M
    content, _ = metrics.content_displacement_cm(joints, p.truth, p.edit_frames, CONTENT_MARGIN)
    return {"objective_cm": objective, "content_cm": content}


def figures(rows: dict[str, list], truth: list, observed: list, reference: FidReference) -> dict[str, dict]:
    """The table: per row, MPJPE on the observed joints, FID_k, foot skating, jitter (+ edit extras)."""
    gt, mask = np.concatenate(truth), np.concatenate(observed)
    table = {}
    for name, parts in rows.items():
        motion = np.concatenate([m for m, _ in parts])
        row = {"mpjpe_cm": metrics.mpjpe_cm(motion, gt, mask), "fid_k": reference.fid_k(motion),
               "foot_skating": metrics.foot_skating_ratio(motion), "jitter": metrics.jitter(motion),
               "mpjpe_local_cm": metrics.mpjpe_cm(ground_relative(motion), ground_relative(gt), mask)}
        extras = [e for _, e in parts if e]
        for key in extras[0] if extras else ():
            row[key] = float(np.mean([e[key] for e in extras]))
        table[name] = row
    return table


def print_table(task: str, table: dict[str, dict]) -> None:
    keys = list(dict.fromkeys(k for row in table.values() for k in row))
    print(f"\n{task}\n{'':14}" + "".join(f"{k:>14}" for k in keys))
    for name, row in table.items():
        print(f"{name:14}" + "".join(f"{row[k]:>14.4g}" if k in row else f"{'—':>14}" for k in keys))


def evaluate(prior, args) -> dict:
    """Run every method on every clip batch of the task; the result's "rows" is the table."""
    clips, training = load_clips(args.data, args.frames, args.clips, args.seed, args.eval, tuple(args.eval_takes))
    reference = fid_reference(training, args)
    rows: dict[str, list] = {}
    truth, observed, times = [], [], {}
    batch = 1 if args.task == "edit" else args.batch
    for lo in tqdm(range(0, len(clips), batch), desc=f"{args.task} batches", unit="batch"):
        p = build(prior, args.task, clips[lo : lo + batch], args, lo)
        truth.append(p.truth)
        observed.append(p.observed)
        for method in args.methods:
            start = time.perf_counter()
            for name, joints in run_method(prior, method, p, args).items():
                rows.setdefault(name, []).append((joints, edit_figures(p, joints) if p.edit else None))
            times[method] = times.get(method, 0.0) + time.perf_counter() - start
    table = {"real": {"mpjpe_cm": 0.0, "fid_k": reference.fid_k(clips),
                      "foot_skating": metrics.foot_skating_ratio(clips), "jitter": metrics.jitter(clips)}}
    table.update(figures(rows, truth, observed, reference))
    sd = [k for k in table if k.startswith("sdedit@")]
    if sd:
        table["sdedit"] = dict(min((table[k] for k in sd), key=lambda r: r["mpjpe_cm"]))
    if args.save_motions:
        motions = {k: np.concatenate([m for m, _ in v]) for k, v in rows.items()}
        np.savez_compressed(args.json.with_suffix(".npz"), truth=np.concatenate(truth), clips=clips, **motions)
    return {"task": args.task, "rows": table, "seconds_per_clip": {k: v / len(clips) for k, v in times.items()}}


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Evaluate DNO and baselines on the paper's tasks.")
    ap.add_argument("--task", choices=TASKS, required=True)
    ap.add_argument("--joints", type=int, default=6, choices=sorted(tasks.JOINT_SETS), help="completion joint set")
    ap.add_argument("--noise", type=float, default=0.05, help="refinement: noise std per coordinate (m)")
    ap.add_argument("--methods", default="dno,lgd,sdedit,raw,smooth", help=f"comma list of {','.join(METHODS)}")
    ap.add_argument("--data", type=Path, required=True, help="folder of .bvh / .bvh.gz takes")
    ap.add_argument("--eval", type=Path, nargs="+", default=None, metavar="DIR",
                    help="clips from every take of these folders (held out, not split) instead of --data's "
                         "validation split; FID_k against all their windows, normalised by --data's training windows")
    ap.add_argument("--eval-takes", nargs="+", default=[], metavar="GLOB",
                    help="with --eval: only the takes whose file name matches (e.g. '007_*' 'HDM_tr_*')")
    ap.add_argument("--clips", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--batch", type=int, default=8, help="clips per DNO batch (edit: always 1)")
    ap.add_argument("--ddim-steps", type=int, default=None, help="default: the prior's own setting")
    ap.add_argument("--steps", type=int, default=None, help="DNO steps (default: the task's paper default)")
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--warmup", type=int, default=None)
    ap.add_argument("--jerk", type=float, default=None,
                    help="in-between / blend / refinement: weight of a Jerk term "
                         "(default tasks.INBETWEEN_JERK / BLEND_JERK; refinement none)")
    ap.add_argument("--lambda-decorr", type=float, default=None, help="DNO: weight of the decorrelation term")
    ap.add_argument("--fit-steps", type=int, default=200, help="edit: DNO steps of the motion → latent fit")
    ap.add_argument("--edit-tol-cm", type=float, default=0.0,
                    help="edit: stop once the target is this close (cm), as the editor does (0: run all steps)")
    ap.add_argument("--lgd-scale", type=float, default=1.0, help="loss-guided diffusion: step length on x0")
    ap.add_argument("--lgd-iters", type=int, default=20, help="loss-guided diffusion: guidance steps per DDIM step")
    ap.add_argument("--lgd-plain", action="store_true", help="loss-guided diffusion: plain (unnormalised) gradient")
    ap.add_argument("--sdedit-t", default="100,300,500,700", help="SDEdit start steps to sweep")
    ap.add_argument("--sigma", type=float, default=2.0, help="smoothing baseline: Gaussian sigma (frames)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--foot-weight", type=float, default=30.0, help="dnofoot: weight of the foot terms")
    ap.add_argument("--gn-iterations", type=int, default=8, help="dnogn: Gauss-Newton steps after DNO")
    ap.add_argument("--save-motions", action="store_true", help="also write every row's joints to OUT.npz")
    add_student_options(ap, f"run the DNO methods ({', '.join(DNO_METHODS)})")
    args = ap.parse_args(argv)
    args.methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in args.methods if m not in METHODS]
    if bad:
        ap.error(f"unknown methods {bad}; choose from {', '.join(METHODS)}")
    args.sdedit_t = [int(t) for t in args.sdedit_t.split(",") if t]
    args.chain_given = args.ddim_steps is not None  # prepare fills in the prior's own
    args.dno = {k: v for k, v in (("steps", args.steps), ("lr", args.lr), ("warmup", args.warmup),
                                  ("lambda_decorr", args.lambda_decorr)) if v is not None}
    return args


def prepare(prior, args: argparse.Namespace) -> None:
    """Settle what parse leaves to the prior: the DDIM steps (default the prior's) and, with --student,
    the student on the prior (in place) and `student` in the DNO settings (args.dno)."""
    args.ddim_steps = args.ddim_steps or prior.ddim_steps
    if use_student(prior, args.student, args.student_refine_t, args.ckpt, args.student_encoder):
        args.dno["student"] = True
        args.student_timesteps = prior.student_timesteps()


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    from dno.prior.prior import load_prior

    torch.set_num_threads(args.threads)
    prior = load_prior(args.ckpt)
    try:
        prepare(prior, args)
    except ValueError as e:
        raise SystemExit(f"evaluate: {e}") from e
    result = evaluate(prior, args)
    result["config"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    result["config"]["load_avg_1min"] = os.getloadavg()[0]
    result["counts"] = {"clips": args.clips}
    print_table(args.task, result["rows"])
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1, default=str))  # default: --eval's list of Paths
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
