"""How well an import's latent fit reproduces a captured clip, through the editor's 2-step chain and the student.

    python -m bench.import_fit --data DIR --clips 8 --json OUT [--student [PATH]] [--ckpt FILE] [--eval DIR ...]
                               [--steps 150] [--lead-steps 50] [--rows chain,student] [--seed 0]

Clips are bench.edit's (`bench.edit.load_clips`: 120-frame validation windows of DIR), or with --eval
windows (--frames, 120) of every take of other folders (motion the prior never saw). Each clip is fitted
as the editor's import fits it: `editing.problems.fit_start` (the 2-step chain's DDIM inversion or a seeded
normal latent, whichever the row's decoding brings closer), then the streamed run of
`editing.problems.import_problem` (`EditConfig.fit_steps` DNO steps at lr 0.05, λ_decorr `FIT_DECORR`, the first
`fit_lead_steps` on the clip's features, a stop at `fit_tol_cm`), stepped by `dno.optim.run.Run` as the session's
worker does.
Rows: chain (the 2-step chain, `Settings.ddim_steps`), student (the prior's student chain, `Settings.student`,
its fit starting from the student's encoder when the prior has one), student_noise (the same without the encoder).
Figures: MPJPE (cm, all joints and frames) of each clip at the start and after the fit (the latent a commit
stores), their medians, steps and seconds per clip, with the machine's load average beside them.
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

from bench.edit import FRAMES, load_clips
from dno.motion.skeleton import CM_PER_M
from dno.optim.run import Run
from dno.prior.data import cached_windows, list_held_out
from dno.prior.student_option import add_student_options, use_student
from editing import EditConfig, Settings
from editing.files import prepare_joints
from editing.problems import decode, fit_start, import_problem

ROWS = ("chain", "student", "student_noise")


def held_out_clips(dirs: list[Path], n: int, seed: int, frames: int = FRAMES,
                   takes: tuple[str, ...] = ()) -> np.ndarray:
    """n windows of `frames` frames (stride 10) of every take of the folders `dirs` (motion the prior never
    saw; only the takes matching the globs `takes`, if any), in the prior's placement."""
    windows = cached_windows(list_held_out(dirs, takes), frames, 10)
    if len(windows) < n:
        raise SystemExit(f"only {len(windows)} windows of {frames} frames in {', '.join(map(str, dirs))}; "
                         "lower --clips or --frames")
    idx = np.sort(np.random.default_rng(seed).choice(len(windows), n, replace=False))
    return np.stack([prepare_joints(windows[i], f"window {i}", frames) for i in idx])


def mpjpe_cm(joints: np.ndarray, clip: np.ndarray) -> float:
    """Mean joint error (cm) of joints against clip, both (F, 22, 3)."""
    return float(np.linalg.norm(joints - clip, axis=-1).mean() * CM_PER_M)


def fit_clip(prior, clip: np.ndarray, settings: Settings) -> dict:
    """The editor's import fit of clip (F, 22, 3) under settings: its start and fitted errors, steps, time."""
    t0 = time.perf_counter()
    z0 = fit_start(prior, clip, settings)
    run = Run(prior, settings.decoding, z0, import_problem(prior, settings, clip))
    while not run.reason:
        run.step()
    seconds = time.perf_counter() - t0
    return {"start_cm": mpjpe_cm(decode(prior, z0, settings).joints, clip),
            "fit_cm": mpjpe_cm(decode(prior, run.shown_z, settings).joints, clip), "steps": run.steps,
            "reason": run.reason, "seconds": seconds}


def fit_row(prior, clips: np.ndarray, settings: Settings) -> dict:
    fits = [fit_clip(prior, c, settings) for c in clips]
    col = lambda k: [f[k] for f in fits]  # noqa: E731
    return {"start_cm": col("start_cm"), "fit_cm": col("fit_cm"), "steps": col("steps"),
            "start_median_cm": float(np.median(col("start_cm"))), "fit_median_cm": float(np.median(col("fit_cm"))),
            "seconds_per_clip": float(np.mean(col("seconds")))}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Import fit error: the 2-step chain and the student, as the editor fits.")
    ap.add_argument("--data", type=Path, required=True, help="folder of takes (bench.edit's clips)")
    ap.add_argument("--eval", type=Path, nargs="+", default=None, metavar="DIR",
                    help="instead: windows of every take of these folders (held-out motion), not DIR's validation")
    ap.add_argument("--frames", type=int, default=FRAMES, help="with --eval: the windows' length")
    ap.add_argument("--eval-takes", nargs="+", default=[], metavar="GLOB",
                    help="with --eval: only the takes whose file name matches (e.g. '007_*' 'HDM_tr_*')")
    ap.add_argument("--clips", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="which validation windows (bench.edit.load_clips)")
    add_student_options(ap, "fit the student row")
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    ap.add_argument("--steps", type=int, default=EditConfig().fit_steps, help="fit steps (EditConfig.fit_steps)")
    ap.add_argument("--lead-steps", type=int, default=EditConfig().fit_lead_steps,
                    help="of them on the clip's features first (EditConfig.fit_lead_steps; 0: joints only)")
    ap.add_argument("--rows", default="chain,student",
                    help="which fits to run (comma list: chain, student, student_noise)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the session's worker uses 1)")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)

    from dno.prior.prior import load_prior

    torch.set_num_threads(args.threads)
    prior = load_prior(args.ckpt)
    rows = args.rows.split(",")
    if unknown := set(rows) - set(ROWS):
        ap.error(f"unknown rows {sorted(unknown)}: choose from {', '.join(ROWS)}")
    if {"student", "student_noise"} & set(rows):
        try:
            use_student(prior, args.student if args.student is not None else "", args.student_refine_t, args.ckpt,
                        args.student_encoder)
        except ValueError as e:
            ap.error(str(e))
    clips = held_out_clips(args.eval, args.clips, args.seed, args.frames, tuple(args.eval_takes)) if args.eval \
        else load_clips(args.data, args.clips, args.seed)
    edit = EditConfig(fit_steps=args.steps, fit_lead_steps=args.lead_steps)
    out, load = {}, [os.getloadavg()[0]]
    for name in rows:
        row_prior = replace(prior, student_encoder=None) if name == "student_noise" else prior
        out[name] = fit_row(row_prior, clips, Settings(edit=edit, student=name != "chain"))
        load.append(os.getloadavg()[0])
        print(f"{name}: fit median {out[name]['fit_median_cm']:.3g} cm (per clip "
              f"{', '.join(f'{e:.2f}' for e in out[name]['fit_cm'])}), {out[name]['seconds_per_clip']:.1f} s per clip",
              flush=True)
    result = {"rows": out, "config": {"data": str(args.data), "eval": list(map(str, args.eval or [])),
                                      "frames": clips.shape[1], "eval_takes": args.eval_takes,
                                      "clips": args.clips, "seed": args.seed,
                                      "student": str(args.student), "ckpt": str(args.ckpt or "assets/prior.pt"),
                                      "fit_steps": args.steps, "fit_lead_steps": args.lead_steps,
                                      "ddim_steps": Settings().ddim_steps, "threads": args.threads,
                                      "load_avg_1min": load}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
