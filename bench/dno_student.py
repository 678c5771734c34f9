"""bench.dno's student section (`--student PATH [--student-refine-t T]`): DNO through the prior's one-call
student chain (`Prior.student_timesteps`) against the DDIM chains it replaces, measured in the same run.

- ms_per_step: one DNO step (`bench.dno.ms_per_step`: 120 frames, batch 1) through the student's chain
  and through the tasks' 4-step and the editor's 2-step chain, on 2 threads and on 1, and each chain's
  time over the student's (issue 19 asks ≥ 3x against the 4-step chain).
- steps_to_converge: refinement (σ 5 cm, the bare criterion, 500 steps) and in-betweening (the key
  poses, 1000 steps) on the same clips as bench.dno's own section, through the student and through the
  4-step chain: steps to bench.dno's rules, the final error (MPJPE in cm over the clips: refinement
  against the clean clips, in-betweening at the key poses), wall seconds, and the student's error over
  the chain's (issue 19 asks ≤ 1.1). With the prior's student encoder (`dno.prior.encoder`), refinement also
  through the student from the encoder's latent of the input smoothed as the lead smooths it ("student_encoded",
  "encoded_error_ratio"); the other rows start from the seed's noise, as the paper does.
- refinement_default: `tasks.refinement` as the editor and the API run it (foot terms, Jerk, the lead, then the
  smooth offsets; 300 steps) through the student and through the 4-step chain: MPJPE (cm) against the clean
  clips, foot skating, wall seconds, and the student's error over the chain's.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from bench.dno import FRAMES, first_within, ms_per_step, noisy_clips, recorded
from dno.evaluation import metrics
from dno.optim import tasks
from dno.prior.prior import Prior

CHAINS = (4, 2)  # the DDIM chains a step through the student is timed against: the tasks' and the editor's
CONVERGE_CHAIN = 4  # the chain the student's steps to converge are compared with (the tasks')
THREADS = (2, 1)  # torch threads of the timing (other jobs on the 2 cores make 2 threads wait on each other)


def student_speed(prior: Prior, frames: int = FRAMES, warmup: int = 3, iters: int = 10) -> dict:
    """Per thread count ("2_threads", "1_thread"): median ms of one DNO step through the student's chain
    ("student") and through each of CHAINS ("ddim_4", ...), and "ddim_4_over_student" etc."""
    threads = torch.get_num_threads()
    out: dict = {}
    for n in THREADS:
        torch.set_num_threads(n)
        row = {"student": ms_per_step(prior, 1, frames, warmup, iters, student=True)}
        row.update({f"ddim_{k}": ms_per_step(prior, k, frames, warmup, iters) for k in CHAINS})
        row.update({f"ddim_{k}_over_student": row[f"ddim_{k}"] / row["student"] for k in CHAINS})
        out[f"{n}_thread" + ("s" if n > 1 else "")] = row
    torch.set_num_threads(threads)
    out["load_avg_1min_at_timing"] = os.getloadavg()[0]
    return out


def _converged(prior: Prior, task: tasks.Task, truth: np.ndarray, rule: str) -> dict:
    """Run the task; its steps to `rule` ("final": within 5% of the final criterion; "keys": RMS key-pose
    error ≤ 3 cm), the final MPJPE (cm) against truth (B, F, 22, 3) on the task's observed joints, seconds."""
    start = time.perf_counter()
    crit, stop, joints = recorded(prior, task)
    steps = first_within(crit, crit[-1] * 1.05) if rule == "final" else first_within(stop, 3.0)
    return {"steps": steps, "of": len(crit), "error_cm": metrics.mpjpe_cm(joints, truth, task.observed),
            "seconds": time.perf_counter() - start}


def _refined(prior: Prior, task: tasks.Task, clips: np.ndarray) -> dict:
    """Solve a `tasks.refinement`: its MPJPE (cm) against the clean clips (B, F, 22, 3), foot skating, seconds."""
    start = time.perf_counter()
    joints = tasks.solve(prior, task).joints
    return {"error_cm": metrics.mpjpe_cm(joints, clips, np.ones(clips.shape[:3], bool)),
            "foot_skating": metrics.foot_skating_ratio(joints), "seconds": time.perf_counter() - start}


def student_converge(prior: Prior, clips: np.ndarray, steps: int | None = None) -> dict:
    """Refinement and in-betweening of clips (B, F, 22, 3) through the student ("student") and through
    the CONVERGE_CHAIN-step chain ("ddim_4"), each with "error_ratio" (student / chain) and its rule.
    steps: DNO steps of every run (default: the tasks' own, 500 and 1000)."""
    noisy, frames = noisy_clips(clips), clips.shape[1]
    length = {} if steps is None else {"steps": steps}
    decodings = {f"ddim_{CONVERGE_CHAIN}": {"ddim_steps": CONVERGE_CHAIN, "student": False},
                 "student": {"student": True}}
    out = {"refinement": {"rule": "within 5% of final; error: MPJPE vs the clean clips"},
           "inbetween": {"rule": "RMS key-pose error <= 3 cm; error: MPJPE at the key poses"}}
    for name, decoding in decodings.items():
        kw = {**decoding, **length}
        out["refinement"][name] = _converged(prior, tasks.paper_refinement(noisy, **kw), clips, "final")
        inbetween = tasks.inbetween(clips[:, 0], clips[:, -1], frames, **kw)
        out["inbetween"][name] = _converged(prior, inbetween, clips, "keys")
        out.setdefault("refinement_default", {"rule": "tasks.refinement's own; error: MPJPE vs the clean clips"})[
            name] = _refined(prior, tasks.refinement(noisy, **kw), clips)
    if prior.student_encoder is not None:  # the student from its encoder's latent of the smoothed input
        z0 = tasks.encode_student(prior, gaussian_filter1d(noisy, tasks.REFINE_LEAD_SIGMA, axis=1, mode="nearest"))
        kw = {"student": True, **length}
        out["refinement"]["student_encoded"] = _converged(prior, tasks.paper_refinement(noisy, z_init=z0, **kw),
                                                          clips, "final")
        out["refinement_default"]["student_encoded"] = _refined(prior, tasks.refinement(noisy, z_init=z0, **kw), clips)
    for row in out.values():
        chain = row[f"ddim_{CONVERGE_CHAIN}"]["error_cm"]
        row["error_ratio"] = row["student"]["error_cm"] / chain
        if "student_encoded" in row:
            row["encoded_error_ratio"] = row["student_encoded"]["error_cm"] / chain
        print(row, flush=True)
    return out
