"""Motion warping (Witkin and Popović, "Motion warping", SIGGRAPH 1995): a smooth displacement of
every joint's curve that meets given poses exactly and leaves the motion's own shape elsewhere.

- `key_offsets`: offsets that put the motion on key poses at key frames, each key's displacement
  easing out over `ramp` frames on either side (frames farther from every key keep the motion). Given
  which feet are planted (`planted_feet`), a foot's displacement over the floor changes only while it
  swings, so the warp does not slide a planted foot (its knee takes half of that timing).
- `seam_offsets`: offsets that make the motion equal a target outside a transition [lo, hi) and,
  inside it, follow the motion's own shape with a cubic displacement that joins both sides with
  matching value and slope (the transition's motion is the motion's, its ends the target's).

Joints are (F, 22, 3) metres; offsets the same shape, to be added to the joints. numpy only.
"""

from __future__ import annotations

import numpy as np

from dno.motion.footlock import LEGS, hermite
from dno.motion.representation import foot_contacts
from dno.motion.skeleton import FOOT_JOINTS, NUM_JOINTS

RAMP = 30  # frames over which a key's displacement eases out (1.5 s at 20 fps)


def ease(s: np.ndarray) -> np.ndarray:
    """1 at s = 0 falling to 0 at s >= 1 with zero first and second derivatives at both ends (quintic)."""
    s = np.clip(np.asarray(s, np.float64), 0.0, 1.0)
    return 1.0 - s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _check(joints: np.ndarray, name: str = "joints") -> np.ndarray:
    a = np.asarray(joints, np.float64)
    if a.ndim != 3 or a.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must be (F, {NUM_JOINTS}, 3) metres, got {a.shape}")
    return a


def planted_feet(joints: np.ndarray) -> np.ndarray:
    """(F, 2) whether the left and right foot of joints (F, 22, 3) is planted (its ankle or toe in contact)."""
    c = foot_contacts(_check(joints)) > 0.5
    return np.stack([c[:, FOOT_JOINTS.index(a)] | c[:, FOOT_JOINTS.index(t)] for _, _, a, t in LEGS], axis=1)


def _swing_timed(distance: np.ndarray, planted: np.ndarray) -> np.ndarray:
    """A key's ease-out progress (F,) from distance (F,) in ramps (0 at the key) re-timed to advance only
    on frame transitions where the foot is not planted at both ends; as it is where a side never swings."""
    progress = np.clip(distance, 0.0, 1.0)
    swings = ~(planted[1:] & planted[:-1])  # (F - 1,) transitions t -> t + 1
    out = progress.copy()
    for side in (np.arange(len(progress)) >= np.argmin(distance), np.arange(len(progress)) <= np.argmin(distance)):
        idx = np.flatnonzero(side)
        idx = idx if distance[idx[0]] == 0 else idx[::-1]  # walk away from the key
        step = np.abs(np.diff(progress[idx]))  # the ramp's advance per transition
        moving = np.where(swings[np.minimum(idx[1:], idx[:-1])], step, 0.0)
        if moving.sum() > 0 and step.sum() > 0:
            out[idx[1:]] = np.cumsum(moving) * (step.sum() / moving.sum())
    return np.clip(out, 0.0, 1.0)


def _solve(weights: np.ndarray, frames: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Offsets (F, D) = weights (F, K) @ c with the keys' errors (K, D) met at their frames."""
    return weights @ np.linalg.solve(weights[frames], errors)


def key_offsets(joints: np.ndarray, frames, poses: np.ndarray, ramp: int = RAMP,
                planted: np.ndarray | None = None) -> np.ndarray:
    """Offsets (F, 22, 3) that move joints (F, 22, 3) onto poses (K, 22, 3) at frames (K,), exactly.

    Each key k contributes c_k ease(|f - f_k| / ramp); the c_k solve the K x K system that makes the
    sum equal each key's error at its frame (diagonal when the keys are `ramp` or more apart). With
    planted (F, 2) (`planted_feet`), each foot's (ankle, toe) offset over the floor eases on the frames
    it swings only (its knee on the mean of that and the body's timing), still exact at the keys."""
    joints, poses = _check(joints), np.asarray(poses, np.float64).reshape(-1, NUM_JOINTS, 3)
    frames = np.asarray(frames, int).reshape(-1)
    if len(frames) != len(poses) or frames.min(initial=0) < 0 or frames.max(initial=0) >= len(joints):
        raise ValueError(f"need one pose per key frame within 0..{len(joints) - 1}, got frames {frames.tolist()} "
                         f"and {len(poses)} poses")
    distance = np.abs(np.arange(len(joints))[:, None] - frames[None]) / max(ramp, 1)  # (F, K) in ramps
    errors = poses - joints[frames]  # (K, 22, 3)
    offsets = _solve(ease(distance), frames, errors.reshape(len(frames), -1)).reshape(joints.shape)
    for side, (_, knee, ankle, toe) in enumerate(LEGS if planted is not None else ()):
        timed = np.stack([_swing_timed(distance[:, k], planted[:, side]) for k in range(len(frames))], axis=1)
        ground = _solve(ease(timed), frames, errors[:, [ankle, toe]][..., [0, 2]].reshape(len(frames), -1))
        offsets[:, [ankle, toe], 0::2] = ground.reshape(len(joints), 2, 2)
        knee_ground = _solve(ease(timed), frames, errors[:, knee, [0, 2]])
        offsets[:, knee, 0::2] = 0.5 * (offsets[:, knee, 0::2] + knee_ground)
    return offsets.astype(np.float32)


def seam_offsets(joints: np.ndarray, target: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Offsets (F, 22, 3) that make joints (F, 22, 3) equal target (F, 22, 3) outside frames [lo, hi),
    and inside that transition a cubic Hermite displacement from its value and slope at frame lo - 1 to
    those at hi (a side the motion does not have stays at the other side's value)."""
    joints, target = _check(joints), _check(target, "target")
    frames = len(joints)
    if target.shape != joints.shape or not 0 <= lo < hi <= frames:
        raise ValueError(f"target {target.shape} must match joints {joints.shape} and the transition [{lo}, {hi}) "
                         f"lie within 0..{frames}")
    d = (target - joints).reshape(frames, -1)

    def side(f: int, g: int) -> tuple[np.ndarray, np.ndarray]:  # value at f and slope per frame towards g
        return d[f], (d[f] - d[g]) * np.sign(f - g) if 0 <= g < frames else np.zeros_like(d[f])

    if lo == 0 and hi == frames:
        raise ValueError("a seam needs target frames on at least one side of the transition")
    p0, m0 = side(lo - 1, lo - 2) if lo > 0 else (d[hi], np.zeros_like(d[hi]))
    p1, m1 = side(hi, hi + 1) if hi < frames else (p0, np.zeros_like(p0))
    length = hi - lo + 1
    s = (np.arange(lo, hi) - (lo - 1)) / length
    d[lo:hi] = hermite(p0, m0, p1, m1, s, length)
    return d.reshape(joints.shape).astype(np.float32)
