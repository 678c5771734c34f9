"""How the chain alone carries the body where it travels: `python -m bench.locomotion CKPT [CKPT ...]`.

    python -m bench.locomotion runs/walk_small/step_01250.pt runs/walk_big/step_01250.pt \
        [--n 64] [--seeds 2] [--frames 120] [--steps 20] [--shift 2] [--contents walk] [--json OUT]

For each prior checkpoint (a prior file or a training run's checkpoint: its EMA), `--seeds` x `--n`
unconditional samples of `--frames` frames through its deterministic DDIM chain (`--steps` steps,
timestep shift `--shift`), with no foot locking, scored by `metrics.locomotion_figures` (the share of
transitions that travel faster than 1 m/s, their skating ratio, the slower toe's speed there) and jitter.
The reference row is the cached validation takes of `--contents` (all of them by default), cut in windows
of the same length. This is the walking specialists' benchmark of assets/MODEL_CARD.md (capacity against
the glide); FID is bench.prior's. Prints JSON; one torch thread unless `--threads`.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from dno.evaluation.metrics import jitter, locomotion_figures
from dno.motion.representation import features_to_joints_np
from dno.prior.data import load_takes
from dno.prior.prior import load_prior


def figures(joints: np.ndarray) -> dict[str, float]:
    """locomotion_figures and jitter of joints (N, F, 22, 3)."""
    return {**locomotion_figures(joints), "jitter": jitter(joints)}


def chain_figures(path: Path, n: int, seeds: int, frames: int, steps: int, shift: float) -> dict:
    """The mean figures of the prior at `path` over `seeds` seeds of n samples (seed s: torch seed s)."""
    prior = replace(load_prior(path), timestep_shift=shift)
    start = time.time()
    rows = [figures(prior.to_joints(prior.sample_features(n, frames, seed, steps)).numpy()) for seed in range(seeds)]
    out = {k: round(float(np.nanmean([r[k] for r in rows])), 4) for k in rows[0]}
    return {**out, "per_seed": rows, "seconds": round(time.time() - start, 1)}


def real_figures(contents: list[str] | None, frames: int, stride: int = 10) -> dict:
    """The figures of the validation takes of `contents` (all when None), windows of `frames`, stride `stride`."""
    takes = load_takes("val")
    if contents:
        takes = takes.only(contents)
    windows = [f[s:s + frames] for f in takes.features if len(f) >= frames
               for s in range(0, len(f) - frames + 1, stride)]
    if not windows:
        raise ValueError(f"no validation take of {contents or 'any content'} has {frames} frames; lower --frames")
    out = {k: round(v, 4) for k, v in figures(features_to_joints_np(np.stack(windows))).items()}
    return {**out, "windows": len(windows)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Locomotion figures of priors' chains (no foot locking).")
    ap.add_argument("ckpts", type=Path, nargs="+", help="prior files or training checkpoints (their EMA)")
    ap.add_argument("--n", type=int, default=64, help="samples per seed")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--steps", type=int, default=20, help="DDIM steps of the chain")
    ap.add_argument("--shift", type=float, default=2.0, help="timestep shift of the chain")
    ap.add_argument("--contents", nargs="+", default=None, help="the reference row's contents (default: all)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = {"config": {k: v for k, v in vars(args).items() if k not in ("ckpts", "json")},
           "real": real_figures(args.contents, args.frames)}
    for path in args.ckpts:
        out[str(path)] = chain_figures(path, args.n, args.seeds, args.frames, args.steps, args.shift)
        print(json.dumps({str(path): {k: v for k, v in out[str(path)].items() if k != "per_seed"}}), flush=True)
    text = json.dumps(out, indent=1, default=str)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)


if __name__ == "__main__":
    main()
