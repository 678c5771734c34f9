"""An edit of the prior's view applied onto the take's own rig, at the native rate.

The edit arrives as the t2m joints before and after (F20, 22, 3) at 20 fps (`take_joints`'
placement); its delta (zero outside the edited windows) is resampled to the native frames. On
each native frame the delta touches, the mapped joints are re-aimed in t2m order (parents
first): at each t2m joint with children, the rotation that takes its current bones (joint →
child) onto the edited ones (the shortest swing for one child, the best-fit rotation for the
pelvis' and upper spine's three) is applied at its source joint, as a change of world rotation
on top of the capture's own, carrying the subtree with it. So no rest pose is involved, twist
and the joints the prior does not see (fingers, twist bones, End Sites) keep their local
rotations, and a zero delta changes nothing. Where the edited limbs' bone lengths differ from the
rig's (the prior's never match exactly), the elbows and knees are first placed by two-bone IK so
that wrists and ankles, what an animator drags and pins, land on their targets. The root's
position channels take the pelvis' remaining offset. Only the changed joints' rotation channels
(Euler in each joint's own order, the set nearest the capture's angles) and the root's position
channels are rewritten, and only on touched frames: every other value is the source's, bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh import channel_starts
from dno.motion.bvh_write import euler_degrees
from dno.motion.joint_map import ancestors
from dno.motion.retarget import snap_fps
from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS
from dno.motion.take import Take, TakeError, TakeView, compact, take_view

_CHUNK = 2048  # native frames solved at once
_LIMBS = [tuple(JOINT_NAMES.index(f"{side}_{part}") for part in chain) for side in ("left", "right")
          for chain in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle"))]
_T2M_CHILDREN = [[c for c, p in enumerate(PARENTS) if p == j] for j in range(len(PARENTS))]


def native_delta(delta: np.ndarray, take: Take, fps: float = FPS) -> np.ndarray:
    """delta (F20, 22, 3) at `fps` → (F, 22, 3) at the take's frames, linear in time, held at the ends."""
    t = np.arange(take.num_frames) * fps / snap_fps(take.fps)  # native frames in `fps` frames
    i0 = np.clip(np.floor(t + 1e-9).astype(int), 0, len(delta) - 1)
    i1 = np.minimum(i0 + 1, len(delta) - 1)
    w = np.clip(t - i0, 0.0, 1.0)[:, None, None]
    return delta[i0] * (1 - w) + delta[i1] * w


def _drivers(view: TakeView, parents: Sequence[int]) -> dict[int, int]:
    """t2m joint → the source joint whose rotation aims its bones: its heaviest source (ties: the
    shallower), kept only if it is an ancestor of its children's sources."""
    depth = {j: len(ancestors(j, parents)) for j in view.used}
    primary = {t: max(view.used, key=lambda j: (view.weights[t, j], -depth[j])) for t in range(len(JOINT_NAMES))}
    out = {}
    for t, kids in enumerate(_T2M_CHILDREN):
        if kids and all(primary[t] in ancestors(primary[k], parents)[1:] for k in kids):
            out[t] = primary[t]
    return out


def _aim(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations taking bone vectors current (N, K, 3) onto target (N, K, 3): the shortest
    swing for K = 1, the best-fit (Kabsch) rotation for K > 1."""
    if current.shape[1] == 1:
        a, b = current[:, 0], target[:, 0]
        a = a / np.linalg.norm(a, axis=-1, keepdims=True).clip(1e-12)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True).clip(1e-12)
        axis = np.cross(a, b)
        angle = np.arctan2(np.linalg.norm(axis, axis=-1), (a * b).sum(-1))
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True).clip(1e-12)
        return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
    h = np.einsum("nki,nkj->nij", current, target)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", vt, u)))  # det(V U^T)
    fix = np.broadcast_to(np.eye(3), h.shape).copy()
    fix[:, 2, 2] = d
    return np.einsum("nji,njk,nlk->nil", vt, fix, u)  # V diag(1, 1, d) U^T


def _reach(targets: np.ndarray, source: np.ndarray) -> np.ndarray:
    """targets (N, 22, 3) with each limb's middle joint (elbow, knee) moved so that the limb, at the
    source's own bone lengths (source (N, 22, 3)), reaches the end target (wrist, ankle) exactly where it
    can: two-bone IK in the plane of the target limb (its bend as the pole)."""
    out = targets.copy()
    for a, b, c in _LIMBS:
        l1 = np.linalg.norm(source[:, b] - source[:, a], axis=-1)
        l2 = np.linalg.norm(source[:, c] - source[:, b], axis=-1)
        d = targets[:, c] - targets[:, a]
        dist = np.clip(np.linalg.norm(d, axis=-1), np.abs(l1 - l2) + 1e-9, l1 + l2 - 1e-9)
        along = d / np.linalg.norm(d, axis=-1, keepdims=True).clip(1e-12)
        pole = targets[:, b] - targets[:, a]
        pole = pole - (pole * along).sum(-1, keepdims=True) * along
        size = np.linalg.norm(pole, axis=-1, keepdims=True)
        if np.any(size < 1e-9):  # a straight target limb: bend the way the source limb bends
            src = source[:, b] - source[:, a]
            src = src - (src * along).sum(-1, keepdims=True) * along
            pole = np.where(size < 1e-9, src, pole)
            size = np.linalg.norm(pole, axis=-1, keepdims=True)
        pole = pole / size.clip(1e-12)
        cos = np.clip((l1**2 + dist**2 - l2**2) / (2 * l1 * dist).clip(1e-12), -1.0, 1.0)
        sin = np.sqrt(1.0 - cos**2)
        out[:, b] = targets[:, a] + l1[:, None] * (cos[:, None] * along + sin[:, None] * pole)
    return out


def _solve(take: Take, view: TakeView, frames: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (N, J, 3, 3) and the world shift (N, 3) that put the mapped joints of `frames`
    at `targets` (N, 22, 3, file units, the take's world)."""
    pos, glob = take.global_transforms(frames)
    targets = _reach(targets, np.einsum("tj,njc->ntc", view.weights, pos))
    subtree = [[d for d in range(take.num_joints) if j in ancestors(d, take.parents)] for j in range(take.num_joints)]
    w = view.weights
    for t, source in _drivers(view, take.parents).items():
        kids = _T2M_CHILDREN[t]
        here = np.einsum("j,njc->nc", w[t], pos)
        current = np.einsum("kj,njc->nkc", w[kids], pos) - here[:, None]
        aim = _aim(current, targets[:, kids] - targets[:, t:t + 1])
        pivot = pos[:, source].copy()
        sub = subtree[source]
        pos[:, sub] = pivot[:, None] + np.einsum("nij,nkj->nki", aim, pos[:, sub] - pivot[:, None])
        glob[:, sub] = np.einsum("nij,nkjl->nkil", aim, glob[:, sub])
    shift = targets[:, 0] - np.einsum("j,njc->nc", w[0], pos)
    return glob, shift


def _nearest_euler(new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """Of the two intrinsic Tait-Bryan angle sets of each rotation (a, b, c) and (a+180, 180-b, c+180),
    each angle shifted by whole turns, the one nearest the source's angles (N, 3), in degrees."""
    alt = new + np.array([180.0, 0.0, 180.0])
    alt[:, 1] = 180.0 - new[:, 1]
    best = []
    for cand in (new, alt):
        cand = old + (cand - old + 180.0) % 360.0 - 180.0
        best.append(cand)
    far = np.abs(best[0] - old).sum(1) > np.abs(best[1] - old).sum(1)
    return np.where(far[:, None], best[1], best[0])


def _root_mover(take: Take) -> int:
    """The shallowest joint with all three position channels (the root in most files)."""
    for j in sorted(range(take.num_joints), key=lambda j: len(ancestors(j, take.parents))):
        if {"Xposition", "Yposition", "Zposition"} <= set(take.channels[j]):
            return j
    raise TakeError(f"{take.source}: no joint has X/Y/Z position channels, so the root cannot move; "
                    f"re-export the take with the root's position channels")


def _write_rows(take: Take, rows: np.ndarray, glob: np.ndarray, shift: np.ndarray,
                changed: Sequence[int], mover: int) -> None:
    """Rewrite rows (N, C) in place: the changed joints' rotation channels and the mover's positions."""
    starts = channel_starts(take.channels)
    for j in changed:
        p = take.parents[j]
        local = glob[:, j] if p < 0 else np.einsum("nji,njk->nik", glob[:, p], glob[:, j])
        cols = [starts[j] + k for k, ch in enumerate(take.channels[j]) if ch.endswith("rotation")]
        order = "".join(take.channels[j][c - starts[j]][0] for c in cols)
        if len(order) != 3:
            raise TakeError(f"{take.source}: joint {take.names[j]!r} has {len(order)} rotation channels; an edit "
                            f"needs three on the joints the prior drives")
        rows[:, cols] = _nearest_euler(euler_degrees(local, order), rows[:, cols])
    p = take.parents[mover]
    local_shift = shift if p < 0 else np.einsum("nji,nj->ni", glob[:, p], shift)
    for k, ch in enumerate(take.channels[mover]):
        if ch.endswith("position"):
            rows[:, starts[mover] + k] += local_shift[:, "XYZ".index(ch[0])]


def apply_edit(take: Take, original: np.ndarray, edited: np.ndarray, fps: float = FPS,
               view: TakeView | None = None, joint_map=None) -> Take:
    """A new Take with the edit (original → edited t2m joints (F20, 22, 3), metres, `take_joints`'
    placement) applied on the take's rig at its native rate; see the module docstring."""
    view = view or take_view(take, joint_map)
    original, edited = np.asarray(original, np.float64), np.asarray(edited, np.float64)
    if original.shape != edited.shape or original.ndim != 3 or original.shape[1:] != (len(JOINT_NAMES), 3):
        raise TakeError(f"an edit is original and edited joints (F, 22, 3) alike; got {original.shape} and "
                        f"{edited.shape}")
    delta = native_delta(edited - original, take, fps) @ view.up / take.metres_per_unit  # back to file units
    touched = np.flatnonzero(np.abs(delta).max(axis=(1, 2)) > 0)
    values = np.array(take.values, dtype=np.float64)
    changed = sorted(set(_drivers(view, take.parents).values()))
    mover = _root_mover(take)
    for at in range(0, len(touched), _CHUNK):
        frames = touched[at:at + _CHUNK]
        pos = take.global_positions(frames, view.used)
        targets = np.einsum("tu,nuc->ntc", view.weights[:, view.used], pos) + delta[frames]
        glob, shift = _solve(take, view, frames, targets)
        rows = values[frames]
        _write_rows(take, rows, glob, shift, changed, mover)
        values[frames] = rows
    return dataclasses.replace(take, values=compact(values, take.decimals), source=f"{take.source} (edited)")
