"""A take: the animator's motion file as read, and the prior's view of it.

`Take` holds the source as read: hierarchy (names, parents, OFFSETs, per-joint channel lists and
order, End Sites), units, frame time and the motion rows at the native rate. It is never
rewritten; an edit makes a new Take (`dno.motion.take_edit.apply_edit`). `read_take` opens BVH
(.bvh / .bvh.gz) and ASF/AMC (`dno.motion.asf`); `write_take` writes a take back in its own
hierarchy, channel order, units, frame time and precision; `take_joints` is the prior's view:
the 22 t2m joints (F20, 22, 3) in metres, Y up, at 20 fps, through the joint map.

Memory: the rows stay float32 when float32 reproduces every value at the file's precision (it
does for the usual 6-decimal files of a human in cm or m), float64 otherwise; kinematics run on
the frames and joints asked for, in chunks, so a 10-minute 120 fps take is never expanded to
per-frame matrices all at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh import Bvh, forward_kinematics, local_rotations, local_translations, read_bvh
from dno.motion.bvh_write import write_channels
from dno.motion.joint_map import JointMap, JointMapError, ancestors, map_matrix, resolve_joint_map
from dno.motion.retarget import UNITS, resample_grid
from dno.motion.skeleton import FPS, JOINT_NAMES

_TYPICAL_EXTENT_M = 1.7  # the larger of height and arm span of an adult's rest pose
_CHUNK = 4096  # frames per kinematics chunk: (4096, J, 3, 3) float64 is ~30 MB for 100 joints


class TakeError(ValueError):
    """A take that cannot be read or used; the message names the file and what to do."""


@dataclass(frozen=True, eq=False)
class Take:
    """A motion file as read. Joints in file (depth-first) order; lengths in file units.

    names (J,), parents (J,) with -1 for the root, offsets (J, 3), channels[j] joint j's channel
    names in file order, end_sites {joint: OFFSET (3,)}, values (F, C) the motion rows (columns in
    joint then channel order), metres_per_unit, unit (a name in dno.motion.retarget.UNITS or
    "given"), decimals (the file's precision), source (path or description), kind ("bvh", "amc").
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: Mapping[int, np.ndarray]
    frame_time: float
    values: np.ndarray
    metres_per_unit: float
    unit: str
    decimals: int = 6
    source: str = "<take>"
    kind: str = "bvh"
    meta: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for array in (self.values, self.offsets, *self.end_sites.values()):
            array.flags.writeable = False  # a take is never rewritten: edits make a new one

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration_s(self) -> float:
        return (self.num_frames - 1) * self.frame_time

    def rows(self, frames: np.ndarray | slice | None = None) -> np.ndarray:
        """Motion rows (F', C) float64 of `frames` (indices or a slice; default all): a new, writable array."""
        return np.array(self.values[slice(None) if frames is None else frames], dtype=np.float64)

    def global_transforms(self, frames: np.ndarray | slice | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Global positions (F', J, 3) in file units and rotations (F', J, 3, 3) of `frames`."""
        rows = self.rows(frames)
        return forward_kinematics(self.parents, local_translations(self.offsets, self.channels, rows),
                                  local_rotations(self.channels, rows))

    def global_positions(self, frames: np.ndarray | None = None, joints: Sequence[int] | None = None) -> np.ndarray:
        """(F', len(joints), 3) float64 positions in file units; only `joints` and their ancestors are
        computed, `_CHUNK` frames at a time."""
        frames = np.arange(self.num_frames) if frames is None else np.asarray(frames)
        joints = list(range(self.num_joints)) if joints is None else list(joints)
        needed = sorted({a for j in joints for a in ancestors(j, self.parents)})
        sub = {j: k for k, j in enumerate(needed)}
        sub_parents = [sub[self.parents[j]] if self.parents[j] >= 0 else -1 for j in needed]
        sub_channels = [self.channels[j] for j in needed]
        starts = np.cumsum([0] + [len(c) for c in self.channels])
        columns = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in needed]).astype(int)
        out = np.empty((len(frames), len(joints), 3))
        for at in range(0, len(frames), _CHUNK):
            rows = self.rows(frames[at:at + _CHUNK])[:, columns]
            pos, _ = forward_kinematics(sub_parents, local_translations(self.offsets[needed], sub_channels, rows),
                                        local_rotations(sub_channels, rows))
            out[at:at + _CHUNK] = pos[:, [sub[j] for j in joints]]
        return out


def rest_positions(offsets: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """(J, 3) joint positions of the rest pose (every rotation identity), in file units."""
    pos = np.zeros((len(parents), 3))
    for j, p in enumerate(parents):
        pos[j] = offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def detect_unit(bvh: Bvh, source: str) -> tuple[float, str]:
    """(metres per unit, unit name) from the extent of the rest pose (every rotation identity) built
    from frame 0's translations; TakeError asks for unit= if implausible. The root and its children
    stand at the origin when they have position channels: some files (Bandai's) hold the capture's
    world position there."""
    translations = local_translations(bvh.offsets, bvh.channels, bvh.values[:1])[0]
    for j, chans in enumerate(bvh.channels):
        if (bvh.parents[j] < 0 or bvh.parents[bvh.parents[j]] < 0) and {"Xposition", "Zposition"} <= set(chans):
            translations[j] = 0.0
    rest, end_sites = rest_positions(translations, bvh.parents), bvh.end_sites
    points = np.concatenate([rest, [rest[j] + np.asarray(o) for j, o in end_sites.items()]]) if end_sites else rest
    extent = float(np.ptp(points, axis=0).max())
    if not np.isfinite(extent) or extent <= 0:
        raise TakeError(f"{source}: every OFFSET is zero, so the units cannot be told; pass unit='cm' (or m, inch)")
    unit = min(UNITS, key=lambda u: abs(np.log(extent * UNITS[u] / _TYPICAL_EXTENT_M)))
    if not 0.5 < extent * UNITS[unit] < 3.5:
        raise TakeError(f"{source}: the rest pose spans {extent:.3g} file units, no plausible body in "
                        f"{', '.join(UNITS)}; pass unit= (a name, or metres per file unit)")
    return UNITS[unit], unit


def compact(values: np.ndarray, decimals: int) -> np.ndarray:
    """values (F, C) as float32 when float32 keeps every value at `decimals` digits, else float64."""
    small = values.astype(np.float32)
    if np.abs(small.astype(np.float64) - values).max(initial=0.0) < 0.45 * 10.0 ** -decimals:
        return small
    return values


def _unit(unit: str | float | None, bvh: Bvh, source: str) -> tuple[float, str]:
    if unit is None:
        return detect_unit(bvh, source)
    if isinstance(unit, str):
        if unit not in UNITS:
            raise TakeError(f"{source}: unknown unit {unit!r}; give one of {', '.join(UNITS)} or metres per unit")
        return UNITS[unit], unit
    return float(unit), "given"


def read_take(path: str | Path, *, unit: str | float | None = None, asf: str | Path | None = None) -> Take:
    """Read a take: .bvh / .bvh.gz, or .amc / .amc.gz with its ASF skeleton (`asf`, or the actor's
    .asf(.gz) beside it). unit: a name in UNITS, metres per file unit, or None to detect."""
    path = Path(path)
    name = path.name.lower()
    if name.endswith((".amc", ".amc.gz")):
        from dno.motion.asf import read_amc_take

        return read_amc_take(path, asf=asf, unit=unit)
    if not name.endswith((".bvh", ".bvh.gz")):
        raise TakeError(f"{path}: unknown take format; open .bvh, .bvh.gz, .amc or .amc.gz")
    bvh = read_bvh(path)
    metres, unit_name = _unit(unit, bvh, str(path))
    return Take(bvh.names, bvh.parents, bvh.offsets, bvh.channels, dict(bvh.end_sites), bvh.frame_time,
                compact(bvh.values, bvh.decimals), metres, unit_name, bvh.decimals, str(path), "bvh")


def write_take(path: str | Path, take: Take) -> None:
    """Write `take` as BVH in its own hierarchy, names, OFFSETs, channel order, units, frame time and
    precision (gzip-compressed if `path` ends in .gz). A take read from BVH and written unedited
    gives back its file's values to the file's precision. A take read from AMC writes as AMC to a
    path ending in .amc / .amc.gz (`dno.motion.asf.write_amc`), as its BVH equivalent otherwise."""
    if Path(path).name.lower().endswith((".amc", ".amc.gz")):
        from dno.motion.asf import write_amc

        return write_amc(path, take)
    write_channels(path, take.names, take.parents, take.offsets, take.channels, take.end_sites,
                   take.rows(), take.frame_time, take.decimals)


@dataclass(frozen=True)
class TakeView:
    """How the prior sees a take: W (22, J) from the joint map, the joints W uses, and `up`, the
    rotation (3, 3) taking the take's world onto Y up (identity for Y-up files)."""

    joint_map: dict
    weights: np.ndarray
    used: tuple[int, ...]
    up: np.ndarray


def take_view(take: Take, joint_map: JointMap | str | Path | None = None) -> TakeView:
    """The joint map of `take` (given, built in or guessed) and its up axis (from pelvis → head)."""
    try:
        resolved = resolve_joint_map(take.names, take.parents, take.offsets, joint_map)
        weights = map_matrix(take.names, resolved)
    except JointMapError as e:
        raise JointMapError(f"{take.source}: {e}") from None
    used = tuple(int(j) for j in np.flatnonzero(np.abs(weights).sum(0)))
    sample = np.unique(np.linspace(0, take.num_frames - 1, min(take.num_frames, 64)).astype(int))
    pos = np.einsum("tj,fjc->ftc", weights[:, used], take.global_positions(sample, used))
    spine = _up_estimate(pos)
    if not np.linalg.norm(spine) > 0:
        raise TakeError(f"{take.source}: the head sits on the pelvis, so which way is up cannot be told")
    axis = np.zeros(3)
    axis[int(np.argmax(np.abs(spine)))] = np.sign(spine[int(np.argmax(np.abs(spine)))])
    view = TakeView(resolved, weights, used, _rotation_onto_y(axis))
    check_legs(view, take)
    return view


def _up_estimate(pos: np.ndarray) -> np.ndarray:
    """(3,) the mean up direction of t2m joints pos (F, 22, 3): pelvis → head and ankles → pelvis, each a
    unit vector per frame (a bent back or a raised leg alone does not turn it; together they rarely do)."""
    def unit(v: np.ndarray) -> np.ndarray:
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return np.divide(v, n, out=np.zeros_like(v), where=n > 0)

    feet = pos[:, [JOINT_NAMES.index("left_ankle"), JOINT_NAMES.index("right_ankle")]].mean(1)
    return (unit(pos[:, JOINT_NAMES.index("head")] - pos[:, 0]) + unit(pos[:, 0] - feet)).mean(0)


def _rotation_onto_y(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the unit axis (±X, ±Y or ±Z) onto +Y (Z up → Y up is x, y, z → x, z, -y)."""
    y = np.array([0.0, 1.0, 0.0])
    if axis @ y > 0.5:
        return np.eye(3)
    if axis @ y < -0.5:
        return Rotation.from_euler("X", 180, degrees=True).as_matrix()
    rotvec = np.cross(axis, y) * (np.pi / 2)
    return Rotation.from_rotvec(rotvec).as_matrix()


def take_joints(take: Take, fps: float = FPS, joint_map: JointMap | str | Path | None = None,
                view: TakeView | None = None) -> np.ndarray:
    """The prior's view: joints (F', 22, 3) float32 in metres, Y up, at `fps`, in the take's own
    placement (no canonicalisation, source bone lengths). Only the frames the resampling reads and
    the joints the map uses are computed."""
    view = view or take_view(take, joint_map)
    i0, i1, w = resample_grid(take.num_frames, take.fps, fps)
    i1 = np.where(w > 0, i1, i0)  # at whole-number rate ratios no second frame is read
    frames, inverse = np.unique(np.concatenate([i0, i1]), return_inverse=True)
    pos = take.global_positions(frames, view.used)  # (F'', U, 3)
    t2m = np.einsum("tu,fuc->ftc", view.weights[:, view.used], pos) * take.metres_per_unit
    a, b = t2m[inverse[: len(i0)]], t2m[inverse[len(i0):]]
    joints = a * (1 - w)[:, None, None] + b * w[:, None, None]
    return (joints @ view.up.T).astype(np.float32)


def check_legs(view: TakeView, take: Take) -> None:
    """A rig whose legs have no length (all mapped leg joints at one place) cannot be edited."""
    frames = np.arange(min(take.num_frames, 8))
    legs = [JOINT_NAMES.index(n) for n in ("left_hip", "left_ankle", "right_hip", "right_ankle")]
    pos = np.einsum("tu,fuc->ftc", view.weights[legs][:, view.used], take.global_positions(frames, view.used))
    if np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1).max() * take.metres_per_unit < 0.05:
        raise JointMapError(f"{take.source}: the legs ({view.joint_map['left_hip']} → "
                            f"{view.joint_map['left_ankle']}) have no length: a rig with no legs")
