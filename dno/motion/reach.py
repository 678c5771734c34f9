"""Kinematic drags: a joint moved to a target by the limb that carries it, the rest of the body kept.

`local_drag(start, result, joint, lo, hi, target)` is the pose the editor shows and commits for a
drag: every joint outside the dragged limb stays where it was in `start`; the limb takes the
shape of an optimiser's `result` re-rooted on the start's limb root (faded out with distance from
the edit, so frames far from it are the start's own), then two-bone IK (shoulder-elbow-wrist,
hip-knee-ankle, the bend plane kept from the pose) or a one-bone swing (elbow, knee, neck, head,
spine) puts the joint at the target over the held frames, the target's displacement spread over
`ramp` neighbouring frames. A wrist target beyond the arm's reach first leans the upper body about
the pelvis (at most LEAN_MAX; the legs and feet stay); what is still beyond the reach is projected
onto the arm's reach sphere. The joints other constraints hold (`Held`: another drag's or a pin's
joint on its frames) are put back at their targets after that, by their own limb's IK, eased over `ramp`
frames about their held frames, so a lean does not move a wrist dragged or pinned nearby.
numpy only; about a millisecond for a 120-frame motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dno.motion.skeleton import PARENTS

TWO_BONE = {20: (16, 18), 21: (17, 19), 7: (1, 4), 8: (2, 5)}  # end joint: (limb root, middle joint)
TOES = {10: 7, 11: 8}  # a dragged toe moves its ankle, carrying the toe along
REACH = 0.995  # of a limb's full length: a target farther than this is projected onto that sphere
ARMS = (20, 21)  # wrists: a target beyond the arm's reach leans the upper body towards it first
UPPER_BODY = 3  # spine1: it and everything below it lean about the pelvis
LEAN_MAX = 0.6  # rad (about 35 degrees): the farthest the upper body leans to carry a shoulder


@dataclass(frozen=True)
class Limb:
    """The joints a drag of `joint` moves: the limb `root` (it stays), the chain `moved` (its
    descendants, the dragged joint among them) and the joint IK aims (`end`: the ankle for a toe)."""

    joint: int
    root: int
    end: int
    moved: tuple[int, ...]


def descendants(j: int) -> list[int]:
    """The joints below j (j excluded), parents before children."""
    out: list[int] = []
    for c, p in enumerate(PARENTS):
        if p == j or p in out:
            out.append(c)
    return out


def limb(joint: int) -> Limb:
    """The limb a drag of `joint` moves (the pelvis: the whole body, rooted at itself)."""
    end = TOES.get(joint, joint)
    root = TWO_BONE[end][0] if end in TWO_BONE else max(PARENTS[end], 0)
    moved = tuple(descendants(root)) if end in TWO_BONE else (end, *descendants(end))
    return Limb(joint, root, end, moved)


def falloff(frames: int, lo: int, hi: int, ramp: int) -> np.ndarray:
    """(F,) weights: 1 on frames lo..hi, easing (cosine) to 0 over `ramp` frames either side."""
    f = np.arange(frames)
    gap = np.maximum(lo - f, f - hi).clip(min=0).astype(np.float64)
    if ramp <= 0:
        return (gap == 0).astype(np.float64)
    return np.where(gap >= ramp, 0.0, 0.5 + 0.5 * np.cos(np.pi * np.minimum(gap, ramp) / ramp))


def _norm(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """|v| over the last axis: np.linalg.norm's values without its per-call overhead (this module makes
    hundreds of small calls per drag update, on the UI thread)."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def _cross(a: np.ndarray, b) -> np.ndarray:
    """a x b over the last axis (3,): np.cross's values without its per-call overhead."""
    a, b = np.asarray(a), np.asarray(b)
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack(np.broadcast_arrays(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), -1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(_norm(v, keepdims=True), 1e-9)


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of v (N, 3): _skew(v) @ x = v x x."""
    k = np.zeros((len(v), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    return k - k.transpose(0, 2, 1)


def _rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations taking directions a (N, 3) onto b (N, 3) (Rodrigues; identity when parallel)."""
    a, b = _unit(a), _unit(b)
    axis, cos = _cross(a, b), np.sum(a * b, -1)
    k = _skew(axis)
    scale = 1.0 / np.maximum(1.0 + cos, 1e-9)
    return np.eye(3)[None] + k + k @ k * scale[:, None, None]


def _swing(pose: np.ndarray, pivot: int, joints: list[int], old: np.ndarray, new: np.ndarray) -> None:
    """Rotate `joints` of pose (N, 22, 3) about `pivot` by the rotation taking direction old onto new."""
    rot = _rotation(old, new)
    rel = pose[:, joints] - pose[:, pivot, None]
    pose[:, joints] = pose[:, pivot, None] + np.einsum("nij,nkj->nki", rot, rel)


def project(root: np.ndarray, target: np.ndarray, length: np.ndarray) -> np.ndarray:
    """target (N, 3) moved onto the sphere of radius REACH·length (N,) about root (N, 3) when beyond it."""
    v = target - root
    d = _norm(v)
    limit = REACH * length
    scale = np.where(d > limit, limit / np.maximum(d, 1e-9), 1.0)
    return root + v * scale[:, None]


def reach_length(joints: np.ndarray, lb: Limb) -> np.ndarray:
    """(F,) the distance from the limb root to its end joint with the limb straight, for joints (F, 22, 3)."""
    chain, j = [], lb.end
    while j != lb.root and j >= 0:
        chain.append(j)
        j = PARENTS[j]
    return sum(_norm(joints[:, c] - joints[:, PARENTS[c]]) for c in chain)


def _aim(pose: np.ndarray, lb: Limb, goal: np.ndarray) -> None:
    """Put the limb's end of pose (N, 22, 3) at goal (N, 3) (within reach): two-bone IK with the
    middle joint kept in its bend plane, or a one-bone swing about the root; the pelvis translates."""
    if lb.root == lb.end:  # the pelvis: the whole body moves with it
        pose += (goal - pose[:, lb.end])[:, None]
        return
    if lb.end not in TWO_BONE:
        _swing(pose, lb.root, list(lb.moved), pose[:, lb.end] - pose[:, lb.root], goal - pose[:, lb.root])
        return
    root, mid = TWO_BONE[lb.end]
    l1 = _norm(pose[:, mid] - pose[:, root])
    l2 = _norm(pose[:, lb.end] - pose[:, mid])
    reach = goal - pose[:, root]
    dist = np.clip(_norm(reach), np.abs(l1 - l2) + 1e-6, l1 + l2)
    u = _unit(reach)
    bend = pose[:, mid] - pose[:, root]
    pole = bend - np.sum(bend * u, -1, keepdims=True) * u
    pole = np.where(_norm(pole, keepdims=True) > 1e-6, pole, _cross(u, [1.0, 0.0, 0.0]))
    along = (l1**2 - l2**2 + dist**2) / (2 * dist)
    new_mid = pose[:, root] + along[:, None] * u + np.sqrt(np.maximum(l1**2 - along**2, 0))[:, None] * _unit(pole)
    below_mid = [j for j in lb.moved if j != mid]
    below_end = descendants(lb.end)  # a foot keeps its orientation: it moves with its ankle
    carried = pose[:, below_end] - pose[:, lb.end, None]
    _swing(pose, root, [mid, *below_mid], pose[:, mid] - pose[:, root], new_mid - pose[:, root])
    new_end = pose[:, root] + dist[:, None] * u
    _swing(pose, mid, below_mid, pose[:, lb.end] - pose[:, mid], new_end - pose[:, mid])
    pose[:, below_end] = pose[:, lb.end, None] + carried


def _keep_bones(pose: np.ndarray, start: np.ndarray, moved: list[int]) -> None:
    """Give the moved joints of pose (F, 22, 3) the bone lengths of start (F, 22, 3), directions kept
    (the prior's result may stretch a limb; the reach is the start's)."""
    for j in moved:  # parents first
        p = PARENTS[j]
        if p >= 0:
            length = _norm(start[:, j] - start[:, p], keepdims=True)
            pose[:, j] = pose[:, p] + _unit(pose[:, j] - pose[:, p]) * length


def _lean(pose: np.ndarray, lb: Limb, goal: np.ndarray, tries: int = 10, limit=LEAN_MAX) -> None:
    """For an arm whose end goal (N, 3) lies beyond its reach: lean the upper body of pose (N, 22, 3)
    about the pelvis (at most `limit` in all, rad, one or (N,) per frame; a few tries as each lean changes
    the direction) so the shoulder comes towards the goal; the pelvis, legs and feet stay."""
    if lb.end not in ARMS or lb.root == lb.end:
        return
    used = np.zeros(len(pose))
    upper = [UPPER_BODY, *descendants(UPPER_BODY)]
    for _ in range(tries):
        shoulder, pelvis = pose[:, lb.root], pose[:, 0]
        to_goal = goal - shoulder
        dist = _norm(to_goal)
        extended = _norm(pose[:, lb.end] - shoulder)  # an arm already straighter may stay so
        short = np.maximum(dist - np.maximum(REACH * reach_length(pose, lb), extended), 0.0)
        if not np.any(short > 1e-4):
            return
        want = shoulder + to_goal / np.maximum(dist, 1e-9)[:, None] * short[:, None]
        a, b = shoulder - pelvis, want - pelvis
        axis = _cross(a, b)
        angle = np.minimum(np.arctan2(_norm(axis), np.sum(a * b, -1)), limit - used)
        used += angle
        turn = np.nonzero(angle > 1e-12)[0]  # the others are at LEAN_MAX (or aligned): the next tries keep them
        if not len(turn):
            return
        skew, angle = _skew(_unit(axis[turn])), angle[turn, None, None]
        rot = np.eye(3)[None] + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
        part, centre = pose[turn], pelvis[turn, None]
        part[:, upper] = centre + np.einsum("nij,nkj->nki", rot, part[:, upper] - centre)
        pose[turn] = part


@dataclass(frozen=True)
class Held:
    """A joint another constraint holds, which a drag keeps there: `joint` at points (hi - lo + 1, 3) on
    frames lo..hi (a drag's target repeated, a pin's points)."""

    joint: int
    lo: int
    hi: int
    points: np.ndarray


def _reach_goal(part: np.ndarray, lb: Limb, aim: np.ndarray) -> np.ndarray:
    """(N, 3) where the limb's end of part (N, 22, 3) can go for aim (N, 3): the aim itself (the pelvis),
    its projection onto the reach sphere (two bones) or onto the bone's sphere about the root (one bone)."""
    length = reach_length(part, lb)
    if lb.root == lb.end:
        return aim
    if lb.end in TWO_BONE:
        return project(part[:, lb.root], aim, length)
    return part[:, lb.root] + _unit(aim - part[:, lb.root]) * length[:, None]


def _keep_held(pose: np.ndarray, part: np.ndarray, idx: np.ndarray, dragged: Limb, held: Held, ramp: int) -> bool:
    """Put held's joint of part (the drag's frames idx of pose, (N, 22, 3)) back where pose (F, 22, 3, before
    the drag) has it, moved onto held's points on its frames, eased over `ramp` frames about them, by its own
    limb's IK (True); nothing when its limb shares a joint the drag puts (the new drag wins) or the drag left it."""
    lb = limb(held.joint)
    owned = {dragged.end} if dragged.root == dragged.end else set(dragged.moved)
    chain = [lb.root, *lb.moved]
    if lb.root == lb.end or owned & set(lb.moved) or not np.any(part[:, chain] != pose[idx][:, chain]):
        return False
    weight = falloff(len(pose), held.lo, held.hi, ramp)[idx]
    rows = np.nonzero(weight > 0)[0]
    if not len(rows):
        return False
    frames, near = idx[rows], np.clip(idx[rows], held.lo, held.hi)
    wanted = pose[frames, held.joint] + (np.asarray(held.points, np.float64)[near - held.lo] - pose[near, held.joint])
    sub = part[rows]
    aim = wanted - (sub[:, held.joint] - sub[:, lb.end])  # a toe: where its ankle goes
    goal = aim if lb.end in TWO_BONE else _reach_goal(sub, lb, aim)  # IK straightens a limb short of it: its best
    _aim(sub, lb, sub[:, lb.end] + weight[rows, None] * (goal - sub[:, lb.end]))
    part[rows] = sub
    return True


def _slip(pose: np.ndarray, part: np.ndarray, idx: np.ndarray, held: Held) -> float:
    """How much farther (m) held's joint is from its points in part (frames idx of pose, (N, 22, 3)) than in
    pose (F, 22, 3), at most over its held frames (0 when none is among idx)."""
    rows = np.nonzero((idx >= held.lo) & (idx <= held.hi))[0]
    if not len(rows):
        return 0.0
    points = np.asarray(held.points, np.float64)[idx[rows] - held.lo]
    after = _norm(part[rows, held.joint] - points)
    return float(np.max(after - _norm(pose[idx[rows], held.joint] - points)))


def _solve(pose: np.ndarray, idx: np.ndarray, lb: Limb, aim: np.ndarray, weight: np.ndarray, near: np.ndarray,
           held: tuple[Held, ...], ramp: int, limit=LEAN_MAX) -> tuple[np.ndarray, np.ndarray, list[Held]]:
    """The drag on frames idx of pose (F, 22, 3): the lean (at most `limit`), the limb's end aimed (aim (N, 3),
    weight (N, 1), near: the held frame of each, in idx) and the held joints put back. Returns the frames'
    joints (N, 22, 3), the end's goals within reach (N, 3) and the held joints put back."""
    part = pose[idx]
    _lean(part, lb, part[:, lb.end] + weight * (aim[near] - part[near, lb.end]), limit=limit)
    aim_at = _reach_goal(part, lb, aim)
    _aim(part, lb, part[:, lb.end] + weight * (aim_at[near] - part[near, lb.end]))
    kept = [h for h in held if _keep_held(pose, part, idx, lb, h, ramp)]
    return part, aim_at, kept


def _lean_cap(frames: int, idx: np.ndarray, lo: int, hi: int, slipped: list[Held], ramp: int) -> np.ndarray:
    """(N,) the lean each of frames idx may take so that the slipped held joints stay within their limbs'
    reach: none on their held frames, easing back to LEAN_MAX over `ramp` frames, or over the frames
    between them and the drag's held frames lo..hi when those are fewer."""
    cap = np.full(len(idx), LEAN_MAX)
    for h in slipped:
        gap = max(h.lo - hi, lo - h.hi, 0)
        cap = np.minimum(cap, LEAN_MAX * (1.0 - falloff(frames, h.lo, h.hi, min(ramp, gap))[idx]))
    return cap


@dataclass(frozen=True)
class Drag:
    """A kinematic drag's outcome: joints (F, 22, 3), the target the joint was put at (3,) (the asked
    one, or its projection onto the limb's reach) and whether it was projected."""

    joints: np.ndarray
    target: np.ndarray
    projected: bool


def local_drag(start: np.ndarray, result: np.ndarray | None, joint: int, lo: int, hi: int, target,
               ramp: int = 10, margin: int = 20, held: tuple[Held, ...] = ()) -> Drag:
    """The drag of `joint` to target (3,) over frames lo..hi of start (F, 22, 3), with the limb shaped by
    an optimiser's result (F, 22, 3) (None: the start's own) faded out over `margin` frames; the
    target's displacement eases in over `ramp` frames either side; the joints `held` by other
    constraints are put back at their points (frames of start)."""
    start = np.asarray(start, np.float64)
    lb, frames = limb(joint), len(start)
    pose = start.copy()
    moved = list(lb.moved)
    if result is not None:
        shape = np.asarray(result, np.float64)
        rerooted = shape[:, moved] - shape[:, lb.root, None] + start[:, lb.root, None]
        pose[:, moved] += falloff(frames, lo, hi, margin)[:, None, None] * (rerooted - start[:, moved])
        _keep_bones(pose, start, moved)
    weight = falloff(frames, lo, hi, ramp)
    idx = np.nonzero(weight > 0)[0]  # the frames the drag moves (lo..hi and the ramp): a contiguous run
    part, weight = pose[idx], weight[idx, None]
    aim = np.asarray(target, np.float64) - (part[:, joint] - part[:, lb.end])  # a toe: where its ankle goes
    near = np.clip(idx, lo, hi) - idx[0]  # the held frame nearest to each moved frame, in part
    part, aim_at, kept = _solve(pose, idx, lb, aim, weight, near, held, ramp)
    slipped = [h for h in kept if _slip(pose, part, idx, h) > 1e-4] if lb.end in ARMS else []
    if slipped:  # a lean took another held arm beyond its reach: lean less about its frames
        cap = _lean_cap(frames, idx, lo, hi, slipped, ramp)
        part, aim_at, _ = _solve(pose, idx, lb, aim, weight, near, held, ramp, cap)
    pose[idx] = part
    shown = pose[lo, joint]
    projected = bool(np.linalg.norm(aim_at[lo - idx[0]] - aim[lo - idx[0]]) > 1e-3)
    return Drag(pose.astype(np.float32), shown.astype(np.float32), projected)
