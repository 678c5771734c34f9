"""Interactive-edit benchmark through the real session API.

    python -m bench.edit --data DIR --clips N --json OUT [--ckpt FILE] [--ddim-steps K] [--threads T]

Clips are 120-frame windows of the validation takes of DIR, fitted to latents by the session's
import (cached under cache/). On each clip, through `editing.Session` exactly as the GUI drives it:
- drag: a wrist 15 cm in a random direction at a random frame in [30, 90), after `Session.grab` (the
  mouse-down hint the GUI sends before the first move; --no-grab measures without it);
- path: the pelvis 30 cm sideways on the ground at a random frame in [30, 90);
- inbetween: a new motion between the clip's first and last poses; inbetween_resized: the same over
  RESIZED_FRAMES frames (another length than the clip's; no content figures);
- blend: the clip, then the first BLEND_FRAMES frames of the next clip placed where it ends, over a
  BLEND_WINDOW-frame transition; content is measured against that target outside the transition.
Each clip is edited as an import leaves it: its latent plus the detail offsets that restore the
captured clip exactly (`EditConfig.keep_detail`; --keep-detail 0 edits the plain fit), so
"original" is the captured motion.
Reported per kind: median and p95 time from the call to the commit, keys_cm (in-between and blend,
measured on the committed motion the editor shows: the worse key pose's RMS error, or the RMS error
of the blend's target frames outside the transition; run_keys_cm: the run's own objective before a
warp; warp_cm: the farthest the warp moved a joint), time to the first streamed
DNO step, iterations, objective error (RMS over the constraint's points), content displacement
(root-relative joints at frames more than CONTENT_MARGIN from the edit) and root drift (pelvis xz there) against
the motion before the edit, and foot skating / jitter of the results; "original" gives the same of
the motions before editing, and reference_foot_skating / reference_jitter the same of each trial's
reference (the clip; a blend's target); seam_jitter is the jitter over a blend's transition and 3
frames either side (reference: the target's hard cut there); planted_slide_cm how far planted toes slide
within their contact runs (p95; reference: the same of the reference). Drags also report `locality`
(dno.evaluation.locality: objective_cm, content_p95_cm, pose_cm {median, p95} outside the wrist's
chain, planted_foot_cm); --drag-cm sets their length, --generated N repeats them on N motions sampled
by the prior (no detail offsets).
ms_per_step is one DNO step of the edit settings (through the student's chain with --student),
reference_ms_per_step one of the paper's (10 DDIM steps, Adam), both on a 120-frame latent in this process.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import torch

from dno.evaluation import locality, metrics
from dno.motion.footlock import contact_runs
from dno.motion.representation import FEATURE_DIM
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES
from dno.optim.criteria import CONTENT_MARGIN, JointTarget
from dno.optim.optimize import DNO, DNOConfig
from dno.optim.tasks import align_after, blend_transition
from dno.prior.data import cached_windows, list_takes, split_files
from dno.prior.prior import fingerprint, load_prior
from dno.prior.student_option import add_student_options, use_student
from editing import EditConfig, Session, Settings
from editing.files import prepare_joints
from editing.history import latent_array
from editing.problems import FIT_DECORR, decode, with_detail

FRAMES = 120
BLEND_FRAMES = 60  # frames of the motion a blend appends (120 + 60 within the prior's 196)
BLEND_WINDOW = 10  # frames of a blend's transition
RESIZED_FRAMES = 150  # frames of an inbetween_resized: an in-between of another length than the clip's
CACHE = Path(__file__).resolve().parent.parent / "cache"


def load_clips(data: Path, n: int, seed: int) -> np.ndarray:
    """n validation windows (n, 120, 22, 3) of DIR, in the prior's placement."""
    val = cached_windows(split_files(list_takes(data, recursive=True))["val"], FRAMES, 10)
    if len(val) < n:
        raise SystemExit(f"only {len(val)} validation windows of {FRAMES} frames in {data}; lower --clips")
    idx = np.sort(np.random.default_rng(seed).choice(len(val), n, replace=False))
    return np.stack([prepare_joints(val[i], f"clip {i}", FRAMES) for i in idx])


def fitted_latents(s: Session, clips: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Latents (n, 120, 263) of the clips by the session's import, and their fit MPJPE (cm) before
    detail offsets, cached per prior and settings."""
    fit = (s.settings.ddim_steps, s.settings.edit.fit_steps, s.settings.edit.fit_tol_cm, s.settings.edit.fit_lead_steps,
           "decorr", FIT_DECORR)
    if s.settings.student:  # through the student: its own fits
        fit += ("student", repr((s.prior.info or {}).get("student")))
        if s.prior.student_refine_t:  # a two-call chain fits its own latents
            fit += ("refine_t", s.prior.student_refine_t)
        if s.prior.student_encoder is not None:  # the fits start from the encoder's latent
            fit += ("encoder", fingerprint(s.prior.student_encoder))
    key = hashlib.sha256(clips.tobytes() + s.prior_id.encode() + repr(fit).encode()).hexdigest()[:16]
    path = CACHE / f"bench_edit_fit_{key}.npz"
    if path.exists():
        d = np.load(path)
        return d["z"], d["fit_cm"].tolist()
    zs, errs = [], []
    for i, clip in enumerate(clips):
        s.import_motion(clip, label=f"clip {i}")
        s.wait()
        zs.append(s.history.current.z)
        fitted = decode(s.prior, s.history.current.z, s.history.current.settings.without_detail()).joints
        errs.append(float(np.linalg.norm(fitted - clip, axis=-1).mean() * CM_PER_M))
        print(f"fit clip {i}: {errs[-1]:.2f} cm MPJPE after {s.history.current.info.get('steps')} steps", flush=True)
    CACHE.mkdir(exist_ok=True)
    np.savez(path, z=np.stack(zs), fit_cm=np.array(errs))
    return np.stack(zs), errs


def document(s: Session, z: np.ndarray, clip: np.ndarray | None) -> Settings:
    """The settings of the clip's document as an import makes it: with the detail offsets that
    restore the captured clip (EditConfig.keep_detail), else the plain fit; a generated motion's
    (clip None) have no detail."""
    if clip is None or not s.settings.edit.keep_detail:
        return s.settings
    return with_detail(s.prior, latent_array(z), s.settings, clip)


class Timer:
    """Listener: times the first DNO step and the commit after `start()`."""

    def __init__(self):
        self.t0, self.first, self.change, self.commit = 0.0, None, None, None
        self.original: np.ndarray | None = None
        self.done = threading.Event()

    def start(self, original: np.ndarray) -> None:
        self.first = self.change = self.commit = None
        self.original = original
        self.done.clear()
        self.t0 = time.perf_counter()

    def __call__(self, e) -> None:
        now = time.perf_counter()
        step, shown = e.snapshot.last_step, e.snapshot.preview
        if e.kind == "step" and step is not None:
            if self.first is None:  # the first streamed optimisation step
                self.first = now - self.t0
            # the first shown motion that differs from the one before the edit (a DNO step shows the
            # latent it started from, a Gauss-Newton step the updated one; rejected tries are not shown)
            if self.change is None and not step.reverted and shown is not None \
                    and shown.frames == len(self.original) and not np.array_equal(shown.joints, self.original):
                self.change = now - self.t0
        elif e.kind in ("commit", "error"):
            self.commit = now - self.t0
            self.done.set()


def trial(s: Session, timer: Timer, z: np.ndarray, kind: str, clip: np.ndarray, rng: np.random.Generator,
          grab: bool = True, other: np.ndarray | None = None, drag_m: float = 0.15) -> dict:
    """One scripted edit of latent z (the clip's import) through the session; its figures."""
    s.load_latent(z, "original", settings=document(s, z, clip))
    s.wait()
    original = s.motion.joints
    frame = int(rng.integers(30, 90))
    if kind == "drag":
        d = rng.normal(size=3)
        joint = "right_wrist" if rng.random() < 0.5 else "left_wrist"
        target = original[frame, JOINT_NAMES.index(joint)] + drag_m * d / np.linalg.norm(d)
        if grab:  # as the GUI does on mouse-down, before the first move
            s.grab(joint, frame)
            s.wait()
        timer.start(original)
        s.drag(joint, frame, tuple(target))
        frames = [frame]
    elif kind == "path":
        timer.start(original)
        a = rng.uniform(0, 2 * np.pi)
        s.set_root_path([frame], [tuple(original[frame, 0, [0, 2]] + 0.3 * np.array([np.cos(a), np.sin(a)]))])
        frames = [frame]
    elif kind == "blend":
        timer.start(original)
        s.blend(other, window=BLEND_WINDOW, seed=int(rng.integers(1 << 30)))
        frames = [FRAMES - 1, FRAMES]
    else:  # inbetween; inbetween_resized: RESIZED_FRAMES frames between the same poses
        length = FRAMES if kind == "inbetween" else RESIZED_FRAMES
        timer.start(original)
        s.inbetween(clip[0], clip[-1], length, seed=int(rng.integers(1 << 30)))
        frames = [0, length - 1]
    timer.done.wait()
    s.wait()
    edited, info = s.motion.joints, s.history.current.info
    before = {"inbetween": clip, "blend": np.concatenate([original, align_after(original[None], other[None])[0]])}
    reference = before.get(kind, original)
    margin = BLEND_WINDOW if kind == "blend" else CONTENT_MARGIN  # a blend keeps everything outside its transition
    pose, root = metrics.content_displacement_cm(edited, reference, frames, margin) \
        if len(edited) == len(reference) else (np.nan, np.nan)  # a resized in-between has no content to keep
    return {"seconds": timer.commit, "first_ms": (timer.first or np.nan) * 1000,
            "change_ms": (timer.change or np.nan) * 1000, "steps": info.get("steps", 0),
            "objective_cm": info.get("objective_cm", np.nan), "content_cm": pose, "root_drift_cm": root,
            "foot_skating": metrics.foot_skating_ratio(edited[None]), "jitter": metrics.jitter(edited[None]),
            "reference_foot_skating": metrics.foot_skating_ratio(reference),
            "reference_jitter": metrics.jitter(reference),
            "reason": info.get("reason", ""), **task_figures(kind, edited, reference, info),
            "figures": locality.drag_figures(original, edited, JOINT_NAMES.index(joint), frame, frame, target)
            if kind == "drag" else None}


def planted_slide_cm(joints: np.ndarray) -> float:
    """How far planted feet slide in joints (F, 22, 3): the 95th percentile over contact runs (a toe below
    metrics.SKATE_HEIGHT on consecutive frames) of the farthest the toe gets over the floor from where
    the run began (cm); 0 without contacts. Slides slower than foot_skating's 0.5 m/s count too."""
    travel = []
    for (toe,) in metrics.TOE_JOINTS:
        for a, b in contact_runs(joints[:, toe, 1] < metrics.SKATE_HEIGHT):
            ground = joints[a:b, toe][:, [0, 2]]
            travel.append(np.linalg.norm(ground - ground[0], axis=-1).max())
    return float(np.percentile(travel, 95)) * CM_PER_M if travel else 0.0


def task_figures(kind: str, edited: np.ndarray, reference: np.ndarray, info: dict) -> dict:
    """An in-between's or blend's figures on the motion shown (edited, reference: (F, 22, 3)); {} for other kinds."""
    if kind not in ("inbetween", "inbetween_resized", "blend"):
        return {}
    rms = lambda a, b: float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))) * CM_PER_M)  # noqa: E731
    out = {"run_keys_cm": info.get("run_objective_cm", info.get("objective_cm", np.nan)),
           "warp_cm": info.get("warp_cm", 0.0), "planted_slide_cm": planted_slide_cm(edited),
           "reference_planted_slide_cm": planted_slide_cm(reference)}
    if kind != "blend":
        return {"keys_cm": max(rms(edited[k], reference[k]) for k in (0, -1)), **out}
    lo, hi = blend_transition(FRAMES, BLEND_WINDOW)
    outside, seam = np.r_[0:lo, hi:len(edited)], slice(lo - 3, hi + 3)
    return {"keys_cm": rms(edited[outside], reference[outside]), **out, "seam_jitter": metrics.jitter(edited[seam]),
            "reference_seam_jitter": metrics.jitter(reference[seam])}


def summary(rows: list[dict], tol_cm: float) -> dict:
    col = lambda k: np.array([r[k] for r in rows], float)  # noqa: E731
    sec = col("seconds")
    tasks = {k: float(np.median(col(k))) for k in ("keys_cm", "run_keys_cm", "warp_cm", "seam_jitter",
                                                    "reference_seam_jitter", "planted_slide_cm",
                                                    "reference_planted_slide_cm") if k in rows[0]}
    if "keys_cm" in tasks:
        tasks["keys_converged"] = float(np.mean(col("keys_cm") <= tol_cm))
    return {"n": len(rows), "median_s": float(np.median(sec)), "p95_s": float(np.percentile(sec, 95)), **tasks,
            "first_update_ms": float(np.nanmedian(col("first_ms"))),
            "first_update_p95_ms": float(np.nanpercentile(col("first_ms"), 95)),
            "first_change_ms": float(np.nanmedian(col("change_ms"))),
            "iterations": float(np.median(col("steps"))), "objective_cm": float(np.median(col("objective_cm"))),
            "converged": float(np.mean(col("objective_cm") <= tol_cm)),
            "content_cm": float(np.median(col("content_cm"))),
            "content_p95_cm": float(np.percentile(col("content_cm"), 95)),
            "root_drift_cm": float(np.median(col("root_drift_cm"))),
            "root_drift_p95_cm": float(np.percentile(col("root_drift_cm"), 95)),
            "foot_skating": float(np.mean(col("foot_skating"))), "jitter": float(np.mean(col("jitter"))),
            "reference_foot_skating": float(np.mean(col("reference_foot_skating"))),
            "reference_jitter": float(np.mean(col("reference_jitter"))),
            **({"locality": locality.summarise([r["figures"] for r in rows])} if rows[0]["figures"] else {})}


def generated_latents(s: Session, n: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n unlabelled motions sampled by the session (seeds seed..seed+n-1): their latents and joints."""
    zs, joints = [], []
    for k in range(n):
        s.generate(seed=seed + k, frames=FRAMES)
        s.wait()
        zs.append(s.history.current.z)
        joints.append(np.array(s.motion.joints))
    return zs, joints


def step_config(settings: Settings) -> DNOConfig:
    """One DNO step of a document's edits, as ms_per_step times it: its chain (the student's, if on) and optimiser."""
    edit = settings.edit
    return DNOConfig(lr=edit.lr, warmup=0, cosine=False, ddim_steps=settings.ddim_steps, optimizer=edit.optimizer,
                     student=settings.student)


def ms_per_step(prior, cfg: DNOConfig, steps: int) -> float:
    """Median wall time (ms) of one DNO step of `cfg` on a 120-frame latent (after one warm-up step)."""
    z = torch.randn(1, FRAMES, FEATURE_DIM, generator=torch.Generator().manual_seed(0))
    wrist = JOINT_NAMES.index("right_wrist")
    dno = DNO(prior, JointTarget.at(FRAMES, [(60, wrist, (0.3, 1.2, 0.3))]), z, cfg)
    dno.step()
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        dno.step()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1000)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Interactive-edit benchmark through editing.Session.")
    ap.add_argument("--data", type=Path, required=True, help="folder of BVH takes (validation split is used)")
    ap.add_argument("--clips", type=int, default=8)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    add_student_options(ap, "edit (Settings.student)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ddim-steps", type=int, default=Settings().ddim_steps)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the session worker")
    ap.add_argument("--kinds", default="drag,path,inbetween")
    ap.add_argument("--trials", type=int, default=2, help="edits of each kind per clip (in-between, blend: 1)")
    ap.add_argument("--no-grab", action="store_true", help="drag without the mouse-down hint (Session.grab)")
    ap.add_argument("--drag-cm", type=float, default=15.0, help="how far each drag moves the wrist")
    ap.add_argument("--generated", type=int, default=0, help="also drag on this many motions sampled by the prior")
    ap.add_argument("--reference-steps", type=int, default=5, help="steps timed for the paper's configuration")
    for f, v in EditConfig().__dict__.items():
        ap.add_argument(f"--{f.replace('_', '-')}", type=type(v) if not isinstance(v, bool) else int, default=v)
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    edit = EditConfig(**{f: (bool(getattr(args, f)) if isinstance(v, bool) else getattr(args, f))
                         for f, v in EditConfig().__dict__.items()})
    settings = Settings(ddim_steps=args.ddim_steps, edit=edit, student=args.student is not None)
    load = {"loadavg_before": os.getloadavg()}
    prior = load_prior(args.ckpt)
    try:
        use_student(prior, args.student, args.student_refine_t, args.ckpt, args.student_encoder)
    except ValueError as e:
        raise SystemExit(f"bench.edit: {e}") from e
    s = Session(prior, settings=settings, autosave=False, threads=args.threads)
    clips = load_clips(args.data, args.clips, args.seed)
    zs, fit_cm = fitted_latents(s, clips)
    timer = Timer()
    s.add_listener(timer)
    rng = np.random.default_rng(args.seed)
    out: dict = {}
    for kind in args.kinds.split(","):
        once = kind in ("inbetween", "inbetween_resized", "blend")
        rows = [trial(s, timer, latent_array(z), kind, clip, rng, not args.no_grab,
                      clips[(i + 1) % len(clips)][:BLEND_FRAMES], args.drag_cm / CM_PER_M)
                for i, (z, clip) in enumerate(zip(zs, clips, strict=True)) for _ in range(1 if once else args.trials)]
        out[kind] = summary(rows, edit.task_tol_cm if once else edit.tol_cm)
        print(kind, json.dumps(out[kind]), flush=True)
        out[kind]["trials"] = [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    if args.generated and "drag" in args.kinds.split(","):  # no detail offsets to hide what the prior moves
        gz, gj = generated_latents(s, args.generated, args.seed)
        rows = [trial(s, timer, latent_array(z), "drag", None, rng, not args.no_grab,
                      gj[(i + 1) % len(gj)][:BLEND_FRAMES], args.drag_cm / CM_PER_M)
                for i, z in enumerate(gz) for _ in range(args.trials)]
        out["drag_generated"] = summary(rows, edit.tol_cm)
        print("drag_generated", json.dumps(out["drag_generated"]), flush=True)
        out["drag_generated"]["trials"] = rows
    originals = []
    for z, clip in zip(zs, clips, strict=True):
        s.load_latent(latent_array(z), settings=document(s, z, clip))
        s.wait()
        originals.append(s.motion.joints)
    originals = np.stack(originals)
    s.close()
    torch.set_num_threads(args.threads)
    ours = step_config(settings)
    out |= {"original": {"foot_skating": metrics.foot_skating_ratio(originals), "jitter": metrics.jitter(originals)},
            "ms_per_step": ms_per_step(s.prior, ours, 20),
            "reference_ms_per_step": ms_per_step(s.prior, DNOConfig(), args.reference_steps)}
    out["reference_s_per_edit"] = out["reference_ms_per_step"] * 300 / 1000  # the paper's 300 steps
    if "drag" in out:
        out["speedup_vs_reference"] = out["reference_s_per_edit"] / out["drag"]["median_s"]
    load["loadavg_after"] = os.getloadavg()
    out["config"] = {"ddim_steps": args.ddim_steps, "threads": args.threads, "grab": not args.no_grab,
                     "clips": args.clips, "trials": args.trials,
                     "prior": str(args.ckpt or "assets/prior.pt"), "student": str(args.student or ""),
                     "student_refine_t": prior.student_refine_t if settings.student else None,
                     "prior_id": s.prior_id, "edit": edit.__dict__,
                     "fit_cm": fit_cm}
    out["machine"] = {**load, "cpus": os.cpu_count()}
    text = json.dumps(out, indent=1)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)


if __name__ == "__main__":
    main()
