"""What a drag needs: pick the handle under the cursor, and intersect rays with planes.

All functions are plain numpy; no GL involved, so they are exact and cheap to test.
"""

from __future__ import annotations

import numpy as np

from render.camera import Camera, Ray

_PARALLEL_EPS = 1e-9


def pick_joint(camera: Camera, size: tuple[int, int], positions: np.ndarray, u: float, v: float,
               radius_px: float = 12.0) -> int | None:
    """Index of the handle nearest to pixel (u, v) within `radius_px`, or None.

    positions: (J, 3) world positions of the handles. Handles behind the eye are ignored; among
    handles at (nearly) the same screen distance the one nearer the camera wins.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return None
    uvw = camera.project(p, size)
    d_px = np.hypot(uvw[:, 0] - u, uvw[:, 1] - v)
    ok = (uvw[:, 2] > camera.near) & (d_px <= radius_px)
    if not ok.any():
        return None
    # Screen distance first (rounded to 1/4 px so a tie goes to depth), then the view depth.
    keys = np.lexsort((uvw[:, 2], np.round(d_px * 4.0)))
    return int(next(i for i in keys if ok[i]))


def ray_plane(ray: Ray, point: np.ndarray, normal: np.ndarray) -> np.ndarray | None:
    """Where `ray` meets the plane through `point` (3,) with `normal` (3,); None if parallel or behind."""
    n = np.asarray(normal, dtype=np.float64)
    denom = float(n @ ray.direction)
    if abs(denom) < _PARALLEL_EPS:
        return None
    t = float(n @ (np.asarray(point, dtype=np.float64) - ray.origin)) / denom
    if t < 0.0:
        return None
    return ray.at(t)


def ray_ground(ray: Ray, height: float = 0.0) -> np.ndarray | None:
    """Where `ray` meets the horizontal plane y = height; None if it never does."""
    return ray_plane(ray, np.array([0.0, height, 0.0]), np.array([0.0, 1.0, 0.0]))


def ray_camera_plane(camera: Camera, ray: Ray, through: np.ndarray) -> np.ndarray | None:
    """Where `ray` meets the plane facing the camera (normal = view direction) through `through` (3,).

    Dragging a joint in this plane keeps it at a constant depth, so it follows the cursor exactly.
    """
    _, _, forward = camera.basis()
    return ray_plane(ray, through, forward)
