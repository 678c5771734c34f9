"""Foot locking: a foot in contact stays on one spot of the floor, by two-bone leg IK.

The classic footskate clean-up (Kovar, Schreiner and Gleicher, "Footskate cleanup for motion
capture editing", SCA 2002), driven by the contacts the prior predicts itself (its four contact
features). The prior's walks glide (see assets/MODEL_CARD.md): the chain's feet slide under a
travelling body, and `Prior.sample` ends with this.

For each leg, every run of contact frames of the toe gets one anchor over the floor: the toe's
horizontal position at the run's middle frame. The foot (ankle and toe together, so its
orientation and height are the motion's own: a foot is never lifted or pushed into the floor)
is moved horizontally onto the anchor. Between two runs the correction follows a cubic that leaves
and reaches each run at the toe's planted speed; before the first run and after the last it eases
out over `blend` frames; `sigma` smooths it. The knee is placed by two-bone IK from the hip, in
the plane of the original knee, and a correction stops short of a straight leg (REACH). What a leg
cannot reach moves the whole body over the floor instead, smoothed and at most `body_shift`.
Every bone keeps its length. numpy only.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from dno.motion.skeleton import FOOT_JOINTS

LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))  # (hip, knee, ankle, toe) of the left and right leg
CONTACT_THRESHOLD = 0.5  # a contact feature above this is a contact
MAX_CONTACT_HEIGHT = 0.10  # m: a toe higher than this is never locked, whatever its contact feature
MIN_RUN = 2  # frames: shorter contact runs are left alone
BLEND = 6  # frames over which a correction fades in before the first run and out after the last
SIGMA = 1.0  # frames: the Gaussian smoothing of the corrections
REACH = 0.97  # of the leg's full length: corrections stop short of a straight leg (a near-straight knee jitters)
BODY_SHIFT = 0.2  # m: the farthest the body is moved for a foot out of reach (0: never)
ROOT_SIGMA = 4.0  # frames: the smoothing of that move
MAX_SHIFT = 0.4  # m: corrections beyond half this ease towards it (a foot does not chase a long glide)


def contact_runs(flags: np.ndarray, min_run: int = MIN_RUN) -> list[tuple[int, int]]:
    """Half-open runs [start, stop) of consecutive True frames of flags (F,), at least min_run long."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(f[1:] != f[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2], strict=True) if b - a >= min_run]


def hermite(p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray, s: np.ndarray,
             length: float) -> np.ndarray:
    """Cubic Hermite curve (len(s), 3) from p0 (slope m0 per frame) to p1 (slope m1), s in [0, 1]."""
    s = s[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * p0 + h10 * length * m0 + h01 * p1 + h11 * length * m1


def anchors_of(toe: np.ndarray, runs: list[tuple[int, int]]) -> np.ndarray:
    """The anchor (len(runs), 3) of each run: the toe at the run's middle frame."""
    return np.array([toe[(a + b - 1) // 2] for a, b in runs])


def _corrections(toe: np.ndarray, runs: list[tuple[int, int]], anchors: np.ndarray, blend: int, sigma: float,
                 max_shift: float) -> np.ndarray:
    """Horizontal offsets (F, 3) that hold the toe (F, 3) on each run's anchor.

    Between two runs the offset follows a cubic from the one run's last frame to the next run's
    first, matching the offset's slope at both ends so that the corrected toe leaves and reaches
    the floor at the speed it has there, zero; before the first run and after the last it eases to
    zero over `blend` frames. A Gaussian of `sigma` frames then smooths the result (0: none).
    """
    frames = len(toe)
    delta = np.zeros((frames, 3))
    for (a, b), anchor in zip(runs, anchors, strict=True):
        delta[a:b, [0, 2]] = anchor[[0, 2]] - toe[a:b, [0, 2]]

    def slope(f: int, g: int) -> np.ndarray:  # the offset's change per frame from f to g, inside a run
        return delta[g] - delta[f]

    for (_, b), (a, _) in zip(runs[:-1], runs[1:], strict=True):
        length = a - (b - 1)
        s = (np.arange(b, a) - (b - 1)) / length
        delta[b:a] = hermite(delta[b - 1], slope(b - 2, b - 1), delta[a], slope(a, a + 1), s, length)
    first, last, zero = runs[0][0], runs[-1][1] - 1, np.zeros(3)
    lo, hi = max(first - blend, 0), min(last + blend, frames - 1)
    if lo < first:
        s = (np.arange(lo, first) - (first - blend - 1)) / (blend + 1)
        delta[lo:first] = hermite(zero, zero, delta[first], slope(first, first + 1), s, blend + 1)
    if hi > last:
        s = (np.arange(last + 1, hi + 1) - last) / (blend + 1)
        delta[last + 1:hi + 1] = hermite(delta[last], slope(last - 1, last), zero, zero, s, blend + 1)
    if sigma > 0:
        delta = gaussian_filter1d(delta, sigma, axis=0, mode="nearest")
    if max_shift > 0:  # saturate: identity up to max_shift / 2, then easing towards max_shift
        size = np.linalg.norm(delta, axis=-1, keepdims=True)
        knee = max_shift / 2
        eased = np.where(size > knee, knee + knee * np.tanh((size - knee) / knee), size)
        delta = delta * (eased / np.maximum(size, 1e-12))
    return delta


def _reachable(hip: np.ndarray, ankle: np.ndarray, delta: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """The largest share s in [0, 1] of each frame's correction with |ankle + s delta - hip| <= reach
    (F,), where a leg already longer than reach keeps its own length as the limit."""
    a = ankle - hip
    limit = np.maximum(reach, np.linalg.norm(a, axis=-1))
    qa, qb, qc = np.sum(delta * delta, -1), 2 * np.sum(a * delta, -1), np.sum(a * a, -1) - limit**2
    inside = np.sum((a + delta) ** 2, -1) <= limit**2
    root = (-qb + np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0.0))) / np.maximum(2 * qa, 1e-12)
    return np.where(inside, 1.0, np.clip(root, 0.0, 1.0))


def _two_bone(hip: np.ndarray, knee: np.ndarray, target: np.ndarray, l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    """The knee (F, 3) for an ankle at target (F, 3) within reach, bones l1, l2 (F,), in the plane of
    the original knee."""
    reach = target - hip
    dist = np.linalg.norm(reach, axis=-1)
    u = reach / np.maximum(dist, 1e-9)[:, None]
    dist = np.clip(dist, np.abs(l1 - l2) + 1e-6, l1 + l2)
    pole = (knee - hip) - np.sum((knee - hip) * u, -1, keepdims=True) * u
    norm = np.linalg.norm(pole, axis=-1, keepdims=True)
    fallback = np.cross(u, np.array([1.0, 0.0, 0.0]))  # a straight leg: bend the knee forward
    pole = np.where(norm > 1e-6, pole / np.maximum(norm, 1e-9), fallback / np.maximum(
        np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-9))
    along = (l1**2 - l2**2 + dist**2) / (2 * dist)
    up = np.sqrt(np.maximum(l1**2 - along**2, 0.0))
    return hip + along[:, None] * u + up[:, None] * pole


def lock_motion(joints: np.ndarray, contacts: np.ndarray, blend: int = BLEND, sigma: float = SIGMA,
                max_shift: float = MAX_SHIFT, body_shift: float = BODY_SHIFT) -> np.ndarray:
    """One motion: joints (F, 22, 3), contact flags (F, 4) in FOOT_JOINTS order → locked joints.

    body_shift > 0 (m): what a leg cannot reach moves the whole body instead, as Kovar et al. let the
    root move: the unreachable part of the corrections, smoothed over ROOT_SIGMA frames and at most
    body_shift long, translates every joint over the floor before the legs are solved again.
    """
    out = np.array(joints, dtype=np.float64)
    columns = {j: i for i, j in enumerate(FOOT_JOINTS)}
    legs = []
    for leg in LEGS:
        hip, knee, ankle, toe = leg
        flags = np.asarray(contacts[:, columns[toe]], dtype=bool) & (out[:, toe, 1] < MAX_CONTACT_HEIGHT)
        runs = contact_runs(flags)
        if runs:  # bone lengths (F,) of thigh and shank: moving the body or the knee keeps them
            bones = (np.linalg.norm(out[:, knee] - out[:, hip], axis=-1),
                     np.linalg.norm(out[:, ankle] - out[:, knee], axis=-1))
            legs.append((leg, runs, anchors_of(out[:, toe], runs), bones))
    if not legs:
        return out.astype(np.asarray(joints).dtype)
    if body_shift > 0:
        push = np.zeros((len(out), 3))
        for (hip, _, ankle, toe), runs, anchors, (l1, l2) in legs:
            delta = _corrections(out[:, toe], runs, anchors, blend, sigma, max_shift)
            push += (1 - _reachable(out[:, hip], out[:, ankle], delta, REACH * (l1 + l2)))[:, None] * delta
        push = gaussian_filter1d(push, ROOT_SIGMA, axis=0, mode="nearest")
        size = np.linalg.norm(push, axis=-1, keepdims=True)
        push *= np.minimum(1.0, body_shift / np.maximum(size, 1e-12))
        out += push[:, None, :]
    for (hip, knee, ankle, toe), runs, anchors, bones in legs:
        delta = _corrections(out[:, toe], runs, anchors, blend, sigma, max_shift)
        moved = np.abs(delta).sum(-1) > 0
        h, k, a = (out[moved, j] for j in (hip, knee, ankle))
        l1, l2 = (b[moved] for b in bones)
        reach = REACH * (l1 + l2)
        d = delta[moved] * _reachable(h, a, delta[moved], reach)[:, None]
        if sigma > 0:  # the share of each correction that fits changes fast: smooth it, then fit again
            d = gaussian_filter1d(d, sigma, axis=0, mode="nearest")
            d = d * _reachable(h, a, d, reach)[:, None]
        out[moved, knee] = _two_bone(h, k, a + d, l1, l2)
        out[moved, ankle] += d
        out[moved, toe] += d
    return out.astype(np.asarray(joints).dtype)


def lock_feet(joints: np.ndarray, contacts: np.ndarray, blend: int = BLEND, sigma: float = SIGMA,
              max_shift: float = MAX_SHIFT, body_shift: float = BODY_SHIFT) -> np.ndarray:
    """joints (N, F, 22, 3) or (F, 22, 3) with contacts (..., F, 4) (features' contact block,
    thresholded at CONTACT_THRESHOLD when not boolean) → joints with the feet locked."""
    joints = np.asarray(joints)
    contacts = np.asarray(contacts)
    if contacts.dtype != bool:
        contacts = contacts > CONTACT_THRESHOLD
    if joints.ndim == 3:
        return lock_motion(joints, contacts, blend, sigma, max_shift, body_shift)
    return np.stack([lock_motion(j, c, blend, sigma, max_shift, body_shift)
                     for j, c in zip(joints, contacts, strict=True)])
