"""From a BVH skeleton to the 22 HumanML3D joints, in metres, 20 fps, canonical placement.

The pipeline (`load_motion` runs all of it, `retarget` all but reading):
1. global joint positions of the source skeleton (dno.motion.bvh), in file units;
2. a joint map: each of the 22 t2m joints is one source joint or a weighted point between several
   (e.g. Bandai's spine3 is the midpoint of Chest and Neck), applied as one (22, J) matrix;
3. units to metres: detected from the skeleton's size (metres, centimetres, millimetres, inches or
   the CMU/cgspeed unit of 0.0254/0.45 m) unless `scale=` is given;
4. resampling to 20 fps by linear interpolation of positions;
5. optionally, the canonical skeleton (`dno.motion.skeleton.to_canonical` with assets/skeleton.json);
6. `dno.motion.placement.canonicalize`: floor at y = 0, first-frame root at the xz origin, first frame
   facing +Z.
The source must be Y-up, as the Bandai and CMU/cgspeed files are.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dno.motion.bvh import Bvh, read_bvh
from dno.motion.joint_map import (  # noqa: F401 (re-exported: the maps' old home)
    BANDAI_MAP,
    CMU_MAP,
    MAPS,
    T2M_MAP,
    JointMap,
    JointMapError,
    JointSpec,
    detect_skeleton,
    map_matrix,
)
from dno.motion.placement import canonicalize
from dno.motion.skeleton import FPS, Skeleton, to_canonical

# Metres per file unit, tried in this order when detecting.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
# Spine chain (pelvis → head joint) plus one leg (hip → ankle) of an adult, in metres.
_TYPICAL_CHAIN_M = 1.3
_SPINE = (0, 3, 6, 9, 12, 15)
_LEGS = ((1, 4, 7), (2, 5, 8))


def chain_length(joints: np.ndarray) -> float:
    """Median over frames of spine (pelvis → head) plus mean leg (hip → ankle) length, joints (F, 22, 3)."""
    def path(idx: Sequence[int]) -> np.ndarray:
        return np.linalg.norm(np.diff(joints[:, list(idx)], axis=1), axis=-1).sum(1)

    return float(np.median(path(_SPINE) + 0.5 * (path(_LEGS[0]) + path(_LEGS[1]))))


def detect_scale(joints: np.ndarray) -> tuple[float, str]:
    """(metres per unit, unit name) for t2m joints (F, 22, 3) in file units, from the body's size."""
    length = chain_length(joints)
    if not np.isfinite(length) or length <= 0:
        raise ValueError("cannot infer units from a degenerate skeleton (zero-length bones); pass scale=")
    unit = min(UNITS, key=lambda u: abs(np.log(length * UNITS[u] / _TYPICAL_CHAIN_M)))
    metres = length * UNITS[unit]
    if not 0.5 < metres < 3.0:
        raise ValueError(f"cannot infer units: spine + leg measure {length:.3g} file units, which is no plausible "
                         f"body in {', '.join(UNITS)}; pass scale= (metres per file unit)")
    return UNITS[unit], unit


def snap_fps(fps: float) -> float:
    """A frame rate from a Frame Time printed rounded (0.0333333 → 30.0): the nearest integer rate
    if within 0.1 %."""
    return float(round(fps)) if abs(fps - round(fps)) < 1e-3 * fps else float(fps)


def resample_grid(num_frames: int, src_fps: float, fps: float = FPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where `fps` frames fall among `num_frames` source frames over the same time span: source
    frames i0 (F',), i1 = i0 + 1 (clamped) and the weight w (F',) of i1 for linear interpolation."""
    src_fps = snap_fps(src_fps)
    n = int(np.floor((num_frames - 1) * fps / src_fps + 1e-6)) + 1
    t = np.arange(n) * (src_fps / fps)  # positions in source frames
    i0 = np.minimum(np.floor(t + 1e-9).astype(int), num_frames - 1)
    i1 = np.minimum(i0 + 1, num_frames - 1)
    return i0, i1, np.clip(t - i0, 0.0, 1.0)


def resample(joints: np.ndarray, src_fps: float, fps: float = FPS) -> np.ndarray:
    """Linear resampling of joints (F, ..., 3) from src_fps to fps, over the same time span."""
    i0, i1, w = resample_grid(joints.shape[0], src_fps, fps)
    w = w.reshape((-1,) + (1,) * (joints.ndim - 1))
    return joints[i0] * (1 - w) + joints[i1] * w


def _canonical_offsets(offsets: np.ndarray | None) -> np.ndarray:
    if offsets is not None:
        return np.asarray(offsets, dtype=np.float64)
    try:
        return Skeleton.load().offsets
    except FileNotFoundError as e:
        raise FileNotFoundError(f"{e}; or pass canonical=False to keep the source bone lengths") from e


def retarget(bvh: Bvh, map_name: str | None = None, *, joint_map: JointMap | None = None,
             scale: float | None = None, fps: float = FPS, canonical: bool = True,
             offsets: np.ndarray | None = None) -> np.ndarray:
    """A parsed BVH → t2m joints (F', 22, 3) float32, metres, `fps`, canonical placement.

    map_name: a key of MAPS, or None to detect it (`detect_skeleton`); joint_map overrides both.
    scale: metres per file unit, or None to detect (`detect_scale`). canonical: retarget onto the
    canonical bone lengths (`offsets` (22, 3), default assets/skeleton.json) with IK + FK.
    """
    if joint_map is None:
        map_name = map_name or detect_skeleton(bvh.names)
        if map_name not in MAPS:
            raise ValueError(f"unknown skeleton map {map_name!r}; known: {sorted(MAPS)}, or pass joint_map=")
        joint_map = MAPS[map_name]
    joints = np.einsum("tj,fjc->ftc", map_matrix(bvh.names, joint_map), bvh.global_positions())
    joints = joints * (scale if scale is not None else detect_scale(joints)[0])
    joints = resample(joints, bvh.fps, fps)
    if canonical:
        joints = to_canonical(joints, _canonical_offsets(offsets))
    return canonicalize(joints).astype(np.float32)


def load_motion(path: str | Path, skeleton: str | None = None, scale: float | None = None, *,
                joint_map: JointMap | None = None, canonical: bool = True,
                offsets: np.ndarray | None = None) -> np.ndarray:
    """Read a .bvh / .bvh.gz and run the full pipeline: joints (F, 22, 3) float32, metres, 20 fps.

    skeleton: a map name in MAPS ("bandai", "cmu", "t2m") or None to detect; see `retarget`.
    """
    return retarget(read_bvh(path), skeleton, joint_map=joint_map, scale=scale, canonical=canonical,
                    offsets=offsets)
