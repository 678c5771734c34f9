"""Sample motions from the prior: `python -m dno.prior.sample --n 8 --frames 120 [--content walk
--style elderly] --out DIR` writes, per sample, a BVH of the 22-joint skeleton and .npy files of
joints (F, 22, 3) and features (F, 263)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dno.motion.representation import joints_to_features
from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS, ik
from dno.prior.prior import Prior, load_prior  # noqa: F401  (re-exported for scripts and benchmarks)


def write_motion_bvh(path: Path, joints: np.ndarray, offsets: np.ndarray) -> None:
    """Joints (F, 22, 3) on the canonical skeleton → BVH with rotations from IK."""
    from dno.motion.bvh import write_bvh

    write_bvh(path, list(JOINT_NAMES), list(PARENTS), offsets, joints[:, 0], ik(joints, offsets), 1.0 / FPS)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Sample motions from the DNO Studio prior.")
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--content", default=None, help="a content label, e.g. walk")
    ap.add_argument("--style", default=None, help="a style label, e.g. elderly")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ddim-steps", type=int, default=None, help="default: the prior's own")
    ap.add_argument("--guidance", type=float, default=2.0, help="classifier-free guidance scale")
    ap.add_argument("--no-foot-lock", action="store_true",
                    help="the chain's joints as they are (see dno.motion.footlock)")
    ap.add_argument("--ckpt", type=Path, default=None, help="prior file (default assets/prior.pt)")
    ap.add_argument("--student", nargs="?", const="", default=None, metavar="PATH",
                    help="sample by the one-call student (dno.prior.distill): the prior file's own, or PATH's")
    ap.add_argument("--out", type=Path, default=Path("out/samples"))
    args = ap.parse_args(argv)
    prior = load_prior(args.ckpt)
    if args.student:
        from dno.prior.distill import attach_student

        attach_student(prior, args.student)
    feats = prior.sample_features(args.n, args.frames, args.seed, args.ddim_steps, args.content, args.style,
                                  args.guidance, student=args.student is not None)
    locked = prior.foot_lock and not args.no_foot_lock
    joints = prior.joints_of(feats, locked)
    # the features of what is written: the chain's own, or those of the locked joints
    raw = (np.stack([joints_to_features(j, prior.offsets) for j in joints]) if locked
           else prior.denormalize(feats).numpy())
    args.out.mkdir(parents=True, exist_ok=True)
    for i in range(args.n):
        stem = args.out / f"sample_{args.seed}_{i:02d}"
        np.save(f"{stem}_joints.npy", joints[i].astype(np.float32))
        np.save(f"{stem}_features.npy", raw[i].astype(np.float32))
        write_motion_bvh(Path(f"{stem}.bvh"), joints[i], prior.offsets)
    label = " ".join(x for x in (args.content, args.style) if x) or "unconditional"
    print(f"wrote {args.n} {label} samples of {args.frames} frames to {args.out}/ (.bvh, _joints.npy, _features.npy)")


if __name__ == "__main__":
    main()
