"""The one BVH writer: any hierarchy, channels and End Sites (`write_channels`), and the rotation
matrices → Euler front end the t2m exports use (`write_bvh`). `dno.motion.bvh.read_bvh` reads
what these write back to the written precision. Files ending in .gz are gzip-compressed.
"""

from __future__ import annotations

import gzip
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

_AXES = "XYZ"
UNIT_SCALES = {"m": 1.0, "cm": 100.0}  # file units per metre that write_bvh offers


def depth_first(parents: Sequence[int]) -> list[int]:
    """Joint indices in the depth-first order a BVH file lists them (children in index order)."""
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    order, stack = [], [j for j, p in enumerate(parents) if p < 0][::-1]
    while stack:
        j = stack.pop()
        order.append(j)
        stack += kids[j][::-1]
    return order


def hierarchy_lines(names: Sequence[str], parents: Sequence[int], offsets: np.ndarray,
                    channels: Sequence[Sequence[str]], end_sites: Mapping[int, np.ndarray],
                    decimals: int = 6) -> tuple[list[str], list[int]]:
    """The HIERARCHY section's lines and the depth-first joint order in which it lists joints.
    offsets (J, 3) and End Site offsets (3,) in file units; channels[j] names joint j's channels."""
    order = depth_first(parents)
    depth = [0] * len(parents)
    for j in order:
        depth[j] = depth[parents[j]] + 1 if parents[j] >= 0 else 0

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.{decimals}f}" for x in v)

    lines = ["HIERARCHY"]
    for i, j in enumerate(order):
        pad = "  " * depth[j]
        head = f"{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}"
        lines += [pad + head, pad + "{", f"{pad}  OFFSET {fmt(offsets[j])}"]
        if channels[j]:
            lines.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}")
        if j in end_sites:
            lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {fmt(end_sites[j])}", f"{pad}  }}"]
        following = depth[order[i + 1]] if i + 1 < len(order) else 0
        lines += ["  " * d + "}" for d in range(depth[j], following - 1, -1)]  # close back to the next joint's level
    return lines, order


def write_channels(path: str | Path, names: Sequence[str], parents: Sequence[int], offsets: np.ndarray,
                   channels: Sequence[Sequence[str]], end_sites: Mapping[int, np.ndarray], values: np.ndarray,
                   frame_time: float, decimals: int = 6) -> None:
    """Write a BVH file: values (F, C) are motion rows with joint j's channels in `channels[j]` order and
    joints in index order; the file lists joints depth-first and reorders the columns to match."""
    values = np.asarray(values)
    starts = np.cumsum([0] + [len(c) for c in channels])
    if values.ndim != 2 or values.shape[1] != starts[-1]:
        raise ValueError(f"values must be (F, {starts[-1]}) for these channels, got {values.shape}")
    if not frame_time > 0:
        raise ValueError(f"frame_time must be a positive number of seconds, got {frame_time}")
    lines, order = hierarchy_lines(names, parents, np.asarray(offsets, np.float64), channels, end_sites, decimals)
    columns = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in order]).astype(int)
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time:.8f}"]
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "wt") as f:  # rows straight to the file: a 10-minute take is ~100 MB of text
        f.write("\n".join(lines) + "\n")
        np.savetxt(f, values[:, columns], fmt=f"%.{decimals}f")


def euler_degrees(rotations: np.ndarray, order: str) -> np.ndarray:
    """(..., 3, 3) → (..., 3) intrinsic Euler angles in degrees, in `order` (e.g. 'ZYX')."""
    flat = rotations.reshape(-1, 3, 3)
    with warnings.catch_warnings():
        # At gimbal lock scipy picks one of the equivalent angle sets; the matrix is still exact.
        warnings.simplefilter("ignore", UserWarning)
        angles = Rotation.from_matrix(flat).as_euler(order, degrees=True)
    return angles.reshape(rotations.shape[:-2] + (3,))


def _check_write_args(J: int, parents: Sequence[int], offsets: np.ndarray, root_positions: np.ndarray,
                      rotations: np.ndarray, order: str, unit: str) -> None:
    F = root_positions.shape[0]
    if len(parents) != J or offsets.shape != (J, 3) or root_positions.shape != (F, 3) \
            or rotations.shape != (F, J, 3, 3):
        raise ValueError(f"write_bvh needs names (J,), parents (J,), offsets (J, 3), rotations (F, J, 3, 3), "
                         f"root_positions (F, 3); got J={J}, {len(parents)} parents, offsets {offsets.shape}, "
                         f"rotations {rotations.shape}, root_positions {root_positions.shape}")
    if sorted(order) != list(_AXES):
        raise ValueError(f"order must be an uppercase permutation of XYZ such as 'ZYX', got {order!r}")
    if unit not in UNIT_SCALES:
        raise ValueError(f"unit must be one of {sorted(UNIT_SCALES)}, got {unit!r}")
    if parents[0] != -1 or any(not -1 < p < j for j, p in enumerate(parents) if j > 0):
        raise ValueError("parents must list the root first (-1) and every parent before its children")


def write_bvh(path: str | Path, names: Sequence[str], parents: Sequence[int], offsets: np.ndarray,
              root_positions: np.ndarray, rotations: np.ndarray, frame_time: float, order: str = "ZYX",
              unit: str = "m", translations: np.ndarray | None = None) -> None:
    """Write a BVH file from rotation matrices; `read_bvh` reads it back to 6 decimals.

    names (J,), parents (J,) with parents[j] < j and -1 for the root only, offsets (J, 3) in metres,
    root_positions (F, 3) in metres, rotations (F, J, 3, 3) local, frame_time in seconds; `order` is
    the intrinsic Euler order written on every joint. `unit="m"` writes metres, which Blender's BVH
    importer (scale 1.0 by default) brings in at true size; `unit="cm"` writes centimetres for
    tools that expect them (Maya, MotionBuilder). The root gets 6 channels, the others 3, unless
    `translations` (F, J, 3) in metres is given: then every joint gets position channels holding
    its translation from its parent per frame. Leaves get an End Site a quarter bone beyond them
    (so viewers draw their bone). The file lists joints depth-first, which can differ from the
    order given (t2m's does).
    """
    offsets, root_positions = np.asarray(offsets, np.float64), np.asarray(root_positions, np.float64)
    rotations = np.asarray(rotations, np.float64)
    _check_write_args(len(names), parents, offsets, root_positions, rotations, order, unit)
    if not frame_time > 0:
        raise ValueError(f"frame_time must be a positive number of seconds, got {frame_time}")
    scale = UNIT_SCALES[unit]
    if translations is None:
        translations = np.zeros(rotations.shape[:2] + (3,))
        translations[:, 0] = root_positions
        moving = {0}
    else:
        moving = set(range(len(names)))
    rot = tuple(f"{a}rotation" for a in order)
    pos = ("Xposition", "Yposition", "Zposition")
    channels = [pos + rot if j in moving else rot for j in range(len(names))]
    angles = euler_degrees(rotations, order)  # (F, J, 3)
    blocks = [np.concatenate([translations[:, j] * scale, angles[:, j]], axis=1) if j in moving else angles[:, j]
              for j in range(len(names))]
    leaves = set(range(len(names))) - set(parents)
    end_sites = {j: offsets[j] * 0.25 * scale for j in leaves}
    write_channels(path, names, parents, offsets * scale, channels, end_sites, np.concatenate(blocks, axis=1),
                   frame_time)
