"""Benchmark of the motion prior against real motion.

    python -m bench.prior --data DIR --n 256 --json OUT [--ckpt assets/prior.pt] [--seeds 3]
                          [--ddim-steps K] [--timestep-shift S] [--frames 120] [--stride 10] [--eval DIR ...]

Real windows come from DIR through the project's own take readers (`dno.prior.data.cached_windows`,
under cache/), on `dno.prior.data.split_files`' train / validation split; with `--eval DIR2 [DIR3 ...]`
the validation set is every take of those folders instead (e.g. ../shared/mocap/cmu and hdm05: motion
the prior never saw), DIR's training windows still the training set and the normalisation. Rows:
- samples: N prior samples per seed, as `Prior.sample` gives them (with its foot locking when the
  prior has it on; then `samples_chain` scores the same seeds' chain output without it). FID_k /
  FID_g against the validation windows; nn_dist is the median distance of each sample to its
  nearest training window (mirrored copies included, since training mirrors). With --seeds > 1
  the figures are means over seeds, with their std and per-seed values beside them.
- real: the validation windows. FIDs against the training windows; nn_dist of validation windows
  to the training windows, i.e. what unseen real motion scores (samples should not be nearer).
- floor: real vs real under the samples' own protocol: n training windows drawn at random (a
  perfect copy of the training distribution, at the samples' set size) against the same
  validation windows, averaged over the seeds (with --eval: how far the training data itself is
  from the held-out folders). `floor_val_halves` is the FID between the two halves
  of the validation windows (split by take): near-duplicate takes of the same actors, contents and
  styles, a tighter figure that also reflects how alike those takes are.
Every FID normalises features by the training windows' mean and std (one fixed scale for all rows:
kinetic energies are heavy-tailed, and a small reference set's std would make the figures incomparable).
fwd_bwd_ms_120 is the median time of one denoiser forward + backward (to the input; the prior's
parameters are frozen, as in DNO) at 120 frames, batch 1, 2 threads, after warm-up, before any sampling.
FIDs grow as sets shrink, so the JSON also records every set's size.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dno.evaluation import metrics
from dno.motion.representation import mirror_joints
from dno.prior.data import cached_windows, train_val_takes
from dno.prior.student_option import add_student_options, use_student

KEYS = ("fid_k", "fid_g", "foot_skating", "jitter", "bone_len_std_cm", "nn_dist", "locomotion",
        "locomotion_skating", "planted_toe_speed")
UNITS = {"fid_k": "", "fid_g": "", "foot_skating": "ratio of transitions", "jitter": "m/s^3",
         "bone_len_std_cm": "cm", "nn_dist": "m (mean per-joint distance, root-relative, facing +Z)",
         "locomotion": "ratio of transitions with the root faster than 1 m/s",
         "locomotion_skating": "foot skating ratio of those transitions",
         "planted_toe_speed": "m/s, the slower toe's mean speed in those transitions"}
Sampler = Callable[[int, int], np.ndarray | dict[str, np.ndarray]]  # (n, seed) -> joints (n, F, 22, 3), or named sets


@dataclass(frozen=True)
class RealSet:
    """Real windows (N, F, 22, 3): training, and validation cut into two halves by take."""

    train: np.ndarray
    val_a: np.ndarray
    val_b: np.ndarray

    @property
    def val(self) -> np.ndarray:
        return np.concatenate([self.val_a, self.val_b])


@dataclass(frozen=True)
class Reference:
    """Features of the real sets, computed once: what every sample set is compared with."""

    val_k: np.ndarray  # (M, 66) kinetic features of the validation windows
    val_g: np.ndarray  # (M, G) geometric features
    train_k: np.ndarray  # (T, 66) kinetic features of the training windows: the normalisation of every FID
    train_g: np.ndarray  # (T, G)
    nn_train: np.ndarray  # (T, F, 22, 3) training windows and their mirror images

    @staticmethod
    def of(real: RealSet) -> Reference:
        val = real.val
        return Reference(metrics.kinetic_features(val), metrics.geometric_features(val),
                         metrics.kinetic_features(real.train), metrics.geometric_features(real.train),
                         np.concatenate([real.train, mirror_joints(real.train)]))


def motion_figures(windows: np.ndarray) -> dict[str, float]:
    """Foot skating, jitter, bone-length std and the feet in locomotion of windows (N, F, 22, 3)."""
    return {"foot_skating": metrics.foot_skating_ratio(windows), "jitter": metrics.jitter(windows),
            "bone_len_std_cm": metrics.bone_length_std_cm(windows), **metrics.locomotion_figures(windows)}


def sample_figures(samples: np.ndarray, ref: Reference) -> dict[str, float]:
    """All KEYS for sample windows (N, F, 22, 3) against the reference sets."""
    if not np.isfinite(samples).all():
        raise FloatingPointError("the prior produced NaN/inf joints; check the checkpoint and --ddim-steps")
    out = {"fid_k": metrics.fid(metrics.kinetic_features(samples), ref.val_k, ref.train_k),
           "fid_g": metrics.fid(metrics.geometric_features(samples), ref.val_g, ref.train_g)}
    out.update(motion_figures(samples))
    out["nn_dist"] = float(np.median(metrics.nn_distance(samples, ref.nn_train)))
    return out


def real_figures(real: RealSet, ref: Reference, n: int, seeds: int) -> tuple[dict, dict, dict]:
    """(the "real" row, the "floor" row, the "floor_val_halves" row)."""
    val = real.val
    train_k, train_g = ref.train_k, ref.train_g
    row = {"fid_k": metrics.fid(train_k, ref.val_k, train_k), "fid_g": metrics.fid(train_g, ref.val_g, train_g)}
    row.update(motion_figures(val))
    row["nn_dist"] = float(np.median(metrics.nn_distance(val, ref.nn_train)))
    draws = [np.random.default_rng(seed).choice(len(real.train), size=min(n, len(real.train)), replace=False)
             for seed in range(seeds)]
    floor = {"fid_k": float(np.mean([metrics.fid(train_k[d], ref.val_k, train_k) for d in draws])),
             "fid_g": float(np.mean([metrics.fid(train_g[d], ref.val_g, train_g) for d in draws]))}
    half_k = [metrics.kinetic_features(h) for h in (real.val_a, real.val_b)]
    half_g = [metrics.geometric_features(h) for h in (real.val_a, real.val_b)]
    halves = {"fid_k": metrics.fid(*half_k, train_k), "fid_g": metrics.fid(*half_g, train_g)}
    return row, floor, halves


def evaluate(real: RealSet, sampler: Sampler, n: int, seeds: int) -> dict:
    """The benchmark's figures (without timing) for `seeds` sample sets of n windows each.

    A sampler that returns several named sets per seed (a dict, e.g. {"samples": ...,
    "samples_chain": ...}) has each scored against the same reference: rows NAME, NAME_std and
    NAME_per_seed for every name.
    """
    ref = Reference.of(real)
    per_seed: dict[str, list[dict]] = {}
    for seed in range(seeds):
        drawn = sampler(n, seed)
        for name, samples in (drawn.items() if isinstance(drawn, dict) else [("samples", drawn)]):
            per_seed.setdefault(name, []).append(sample_figures(samples, ref))
            print(f"{name} seed {seed}: " + ", ".join(f"{k} {v:.4g}" for k, v in per_seed[name][-1].items()),
                  flush=True)
    result = {}
    for name, rows in per_seed.items():
        table = np.array([[row[k] for k in KEYS] for row in rows])
        result[name] = dict(zip(KEYS, map(float, table.mean(0)), strict=True))
        result[f"{name}_std"] = dict(zip(KEYS, map(float, table.std(0)), strict=True))
        result[f"{name}_per_seed"] = rows
    real_row, floor, halves = real_figures(real, ref, n, seeds)
    return {
        **result,
        "real": real_row,
        "floor": floor,
        "floor_val_halves": halves,
        "counts": {"samples_per_seed": n, "seeds": seeds, "train": len(real.train), "val": len(real.val_a) +
                   len(real.val_b), "val_a": len(real.val_a), "val_b": len(real.val_b),
                   "nn_reference": len(ref.nn_train)},
        "units": UNITS,
    }


# --- real data, the prior, timing --------------------------------------------------------------

def load_real(data_dir: Path, frames: int, stride: int, held_out: list[Path] | None = None) -> RealSet:
    """Training and validation windows of DIR; the validation takes alternate between halves. held_out:
    folders whose every take is the validation set instead (DIR's training takes stay the training set)."""
    train, val, where = train_val_takes(data_dir, held_out)
    if len(val) < 2:
        raise ValueError(f"only {len(val)} validation takes in {where}; the benchmark needs at least 2")
    return RealSet(cached_windows(train, frames, stride), cached_windows(val[0::2], frames, stride),
                   cached_windows(val[1::2], frames, stride))


def prior_sampler(prior, frames: int, ddim_steps: int | None, batch: int, student: bool = False) -> Sampler:
    """A Sampler drawing from the prior as `prior.sample` does, in batches; batch b of seed s uses
    seed 1000 s + b. When the prior locks feet, each seed also gives the same chain outputs unlocked
    ("samples_chain"), so the chain runs once for both. student: the same latents through the
    prior's one-call student instead of its sampling chain."""
    from tqdm import tqdm

    def sample(n: int, seed: int) -> np.ndarray | dict[str, np.ndarray]:
        sizes = [min(batch, n - lo) for lo in range(0, n, batch)]
        feats = [prior.sample_features(size, frames, seed=1000 * seed + b, ddim_steps=ddim_steps, student=student)
                 for b, size in enumerate(tqdm(sizes, desc=f"sample seed {seed}", unit="batch"))]
        locked = np.concatenate([prior.joints_of(x, prior.foot_lock) for x in feats])
        if not prior.foot_lock:
            return locked
        return {"samples": locked, "samples_chain": np.concatenate([prior.joints_of(x, False) for x in feats])}

    return sample


def time_decode(prior, frames: int = 120, ddim_steps: int | None = None, student: bool = False,
                iters: int = 10) -> float:
    """Median ms of one decode without gradients, z (1, frames, 263) → x0: the sampling chain, or the
    student's one call; on 2 threads, after 2 warm-up calls."""
    import torch

    torch.set_num_threads(2)
    times = []
    for i in range(2 + iters):
        start = time.perf_counter()
        prior.sample_features(1, frames, seed=i, ddim_steps=ddim_steps, student=student)
        if i >= 2:
            times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def time_fwd_bwd(model, frames: int = 120, warmup: int = 10, iters: int = 50) -> float:
    """Median ms of model(x (1, frames, 263), t (1,)) followed by backward to x, on 2 threads."""
    import torch

    from dno.motion.representation import FEATURE_DIM

    torch.set_num_threads(2)
    x = torch.randn(1, frames, FEATURE_DIM, requires_grad=True)
    t = torch.full((1,), 500, dtype=torch.long)
    times = []
    for i in range(warmup + iters):
        start = time.perf_counter()
        model(x, t).square().mean().backward()
        if i >= warmup:
            times.append((time.perf_counter() - start) * 1e3)
        x.grad = None
    return float(np.median(times))


def print_table(result: dict) -> None:
    rows = [("samples", result["samples"]), ("  ± seeds", result["samples_std"])]
    if "samples_chain" in result:
        rows += [("  chain", result["samples_chain"]), ("  ± seeds", result["samples_chain_std"])]
    rows += [("real", result["real"]),
            ("floor", result["floor"]), ("val halves", result["floor_val_halves"])]
    widths = [max(16, len(k) + 2) for k in KEYS]
    print(f"{'':10}" + "".join(f"{k:>{w}}" for k, w in zip(KEYS, widths, strict=True)))
    for name, row in rows:
        print(f"{name:10}" + "".join(f"{row[k]:>{w}.4g}" if k in row else " " * w
                                     for k, w in zip(KEYS, widths, strict=True)))
    print(f"fwd+bwd at 120 frames: {result['fwd_bwd_ms_120']:.2f} ms; sets: {result['counts']}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Compare prior samples with real motion windows.")
    ap.add_argument("--data", type=Path, required=True, help="folder of .bvh / .bvh.gz takes")
    ap.add_argument("--n", type=int, default=256, help="samples per seed")
    ap.add_argument("--json", type=Path, required=True, help="where to write the figures")
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default: assets/prior.pt)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--ddim-steps", type=int, default=None, help="default: the prior's own setting")
    ap.add_argument("--timestep-shift", type=float, default=None,
                    help="DDIM spacing shift of the samples (default: the prior's own setting)")
    ap.add_argument("--no-foot-lock", action="store_true",
                    help="score the chain's samples only, without the prior's foot locking (dno.motion.footlock)")
    add_student_options(ap, "score the samples (the same latents)")
    ap.add_argument("--eval", type=Path, nargs="+", default=None, metavar="DIR",
                    help="score against every take of these folders (held out: not split), normalised by "
                         "--data's training windows, instead of --data's own validation split")
    ap.add_argument("--frames", type=int, default=120, help="window length (frames at 20 fps)")
    ap.add_argument("--stride", type=int, default=10, help="frames between real windows")
    ap.add_argument("--batch", type=int, default=64, help="samples per sampling batch")
    args = ap.parse_args(argv)
    if args.n < 2 or args.seeds < 1:
        ap.error("--n must be at least 2 and --seeds at least 1")

    import torch

    from dno.prior.prior import load_prior

    torch.set_num_threads(2)
    prior = load_prior(args.ckpt)
    if args.timestep_shift is not None:
        prior.timestep_shift = args.timestep_shift
    if args.no_foot_lock:
        prior.foot_lock = False
    try:
        student = use_student(prior, args.student, args.student_refine_t, args.ckpt, args.student_encoder)
    except ValueError as e:
        ap.error(str(e))
    # Timed first, before the benchmark's own sampling has kept both cores busy for minutes.
    fwd_bwd_ms, load_at_timing = time_fwd_bwd(prior.student if student else prior.model, 120), os.getloadavg()[0]
    decode_ms = time_decode(prior, 120, args.ddim_steps, student)
    real = load_real(args.data, args.frames, args.stride, args.eval)
    sampler = prior_sampler(prior, args.frames, args.ddim_steps, args.batch, student)
    result = evaluate(real, sampler, args.n, args.seeds)
    result["fwd_bwd_ms_120"] = fwd_bwd_ms
    result["decode_ms_120"] = decode_ms  # one sample's decode: the sampling chain, or the student's call
    # Other jobs on the 2 cores slow the timing down; the load average says how busy they were.
    calls = len(prior.student_timesteps()) if student else args.ddim_steps or prior.sample_steps or prior.ddim_steps
    result["config"] = {"ckpt": str(args.ckpt or "assets/prior.pt"), "frames": args.frames, "stride": args.stride,
                        "ddim_steps": calls,
                        "timestep_shift": prior.timestep_shift, "foot_lock": prior.foot_lock, "data": str(args.data),
                        "eval": [str(d) for d in args.eval] if args.eval else None,
                        "student": args.student if student else None,
                        "student_refine_t": prior.student_refine_t if student else None,
                        "load_avg_1min_at_timing": load_at_timing}
    print_table(result)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
