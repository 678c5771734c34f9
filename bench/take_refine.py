"""Refining noisy long takes through `editing.Session` (editing.take_refine), against the clean take and smoothing.

    python -m bench.take_refine --data DIR --json OUT [--noise-cm 5] [--seed 0] [--threads 1] [--prior FILE]

DIR is the shared mocap folder (DIR/bandai, DIR/cmu). The takes: the longest Bandai validation take
(the prior's studio, a take it never trained on), a 30 s take of Bandai validation walks joined end to end
and resampled to 120 fps (bench.take_files), and two CMU iClone takes at 60 fps (another studio and rig):
the longest one and a dance, 005_18, which the prior cannot make. Each gets a noisy copy written with the
project's writer: every rotation channel and the root's position get white noise, scaled so that the t2m
joints move `--noise-cm` on average (a capture's jitter is in its solved rotations, so it is correlated along
each limb, unlike the evaluation's noise on the joints). The noisy file is opened as a take, refined whole
(`Session.refine()`, the session's default settings) and compared at 20 fps with the clean take's joints:
MPJPE (cm), jitter (m/s³), foot skating ratio, for the refined take, the noisy one and the smoothing
baseline (Gaussian, 2 frames at 20 fps, as dno.evaluation's); seconds from the call to `wait()` returned;
windows and how many came back smoothed (motion the prior cannot make). The machine's load before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.take_files import join_takes, resample_take
from dno.evaluation import metrics
from dno.motion.bvh import channel_starts
from dno.motion.retarget import resample, snap_fps
from dno.motion.skeleton import FPS
from dno.motion.take import Take, read_take, take_joints, write_take
from dno.optim import baselines
from dno.prior.data import list_takes, split_files

SMOOTH_SIGMA = 2.0  # frames at 20 fps: the smoothing baseline's


def joints20(take: Take) -> np.ndarray:
    """The take's t2m joints at 20 fps, as a take document's `source` is made."""
    fps = snap_fps(take.fps)
    return resample(take_joints(take, fps), fps, FPS)


def noisy_take(take: Take, noise_cm: float, seed: int) -> Take:
    """`take` with white noise on every rotation channel and on the root's position (the first frame kept),
    scaled so that its t2m joints move `noise_cm` on average."""
    rng = np.random.default_rng(seed)
    rows = take.rows()
    noise = np.zeros_like(rows)
    starts = channel_starts(take.channels)
    for j, chans in enumerate(take.channels):
        for k, ch in enumerate(chans):
            col = starts[j] + k
            if ch.lower().endswith("rotation"):
                noise[1:, col] = rng.normal(0.0, 1.0, len(rows) - 1)  # degrees
            elif take.parents[j] == -1:
                noise[1:, col] = rng.normal(0.0, 0.02 / take.metres_per_unit, len(rows) - 1)  # 2 cm
    clean = joints20(take)
    trial = joints20(replace(take, values=rows + noise))
    scale = noise_cm / 100.0 / float(np.linalg.norm(trial - clean, axis=-1).mean())
    return replace(take, values=rows + noise * scale, source=f"{take.source} + noise")


def figures(joints: np.ndarray, clean: np.ndarray) -> dict:
    return {"mpjpe_cm": round(metrics.mpjpe_cm(joints[None], clean[None]), 2),
            "jitter": round(metrics.jitter(joints[None]), 1),
            "foot_skating": round(metrics.foot_skating_ratio(joints[None]), 3)}


def refine_take(clean: Take, name: str, args, out_dir: Path) -> dict:
    from editing import Session

    path = out_dir / f"{name}_noisy.bvh"
    write_take(path, noisy_take(clean, args.noise_cm, args.seed))
    reference = joints20(clean)
    with Session.open(path, args.prior, autosave=False, threads=args.threads) as s:
        s.wait()
        doc = s._doc
        noisy = np.asarray(doc.source, np.float64)
        t = time.perf_counter()
        s.refine()
        s.wait()
        seconds = time.perf_counter() - t
        refined, label = np.asarray(doc.motion.joints, np.float64), s.snapshot().labels[-1]
    n = min(len(reference), len(refined))
    smooth = baselines.smooth(noisy[None], SMOOTH_SIGMA)[0]
    row = {"seconds": round(seconds, 1), "duration_s": round(clean.duration_s, 1), "fps": snap_fps(clean.fps),
           "windows": len(doc.grid), "label": label,
           "refine": figures(refined[:n], reference[:n]), "smoothing": figures(smooth[:n], reference[:n]),
           "noisy": figures(noisy[:n], reference[:n]), "clean": figures(reference[:n], reference[:n])}
    print(name, json.dumps(row), flush=True)
    return row


def takes(data: Path, out_dir: Path) -> dict[str, Take]:
    val = split_files(list_takes(data / "bandai", recursive=True))["val"]
    longest = max(val, key=lambda p: read_take(p).duration_s)
    walks = [p for p in val if "_walk_" in p.name]
    joined = out_dir / "bandai_walks_30s_120fps.bvh"
    write_take(joined, resample_take(join_takes(walks, 30.0), 120.0))
    cmu = sorted((data / "cmu").glob("*.bvh.gz"))
    out = {"bandai_longest_val": read_take(longest), "bandai_walks_30s_120fps": read_take(joined)}
    if cmu:
        out["cmu_longest"] = read_take(max(cmu, key=lambda p: read_take(p).duration_s))
        dance = data / "cmu" / "005_18.bvh.gz"
        if dance.is_file():
            out["cmu_dance_005_18"] = read_take(dance)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="the shared mocap folder (with bandai/ and cmu/)")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--noise-cm", type=float, default=5.0, help="mean joint displacement of the noise (cm)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="the session's torch threads")
    ap.add_argument("--prior", type=Path, default=None, help="prior file (default: the shipped one)")
    ap.add_argument("--only", nargs="+", default=None, help="only these takes (names as in the JSON)")
    args = ap.parse_args()
    out = {"load_before": os.getloadavg()[0], "noise_cm": args.noise_cm, "seed": args.seed, "threads": args.threads}
    with tempfile.TemporaryDirectory() as tmp:
        for name, take in takes(args.data, Path(tmp)).items():
            if args.only is None or name in args.only:
                out[name] = refine_take(take, name, args, Path(tmp))
    out["load_after"] = os.getloadavg()[0]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
