"""Orbit camera: view/projection matrices, pixel <-> world mapping, orbit / pan / zoom / follow.

Conventions: world is Y up, metres. Matrices act on column vectors (`clip = proj @ view @ [p, 1]`)
and are float64 numpy arrays; the renderer transposes them for GL. Pixels are image coordinates:
origin at the top-left corner, u to the right, v down, pixel (i, j) covers [i, i+1) x [j, j+1), so
its centre is (i + 0.5, j + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

_UP = np.array([0.0, 1.0, 0.0])
_MAX_PITCH = math.radians(89.0)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Ray:
    """A world-space ray; `direction` is a unit vector (3,)."""

    origin: np.ndarray
    direction: np.ndarray

    def at(self, t: float) -> np.ndarray:
        return self.origin + t * self.direction


@dataclass(frozen=True)
class Camera:
    """An orbit camera looking at `target` from `distance` metres.

    yaw rotates about +Y (yaw = 0 puts the eye on the +Z side, looking at the character's front),
    pitch is the elevation of the eye above the target's horizontal plane (radians). A camera is
    immutable, so its eye, basis and matrices are computed once and returned read-only (a UI frame
    asks for them a dozen times).
    """

    target: tuple[float, float, float] = (0.0, 0.9, 0.0)
    yaw: float = math.radians(30.0)
    pitch: float = math.radians(15.0)
    distance: float = 4.0
    fov_y: float = math.radians(40.0)
    near: float = 0.05
    far: float = 200.0

    # ---- matrices -------------------------------------------------------------------------

    @cached_property
    def eye(self) -> np.ndarray:
        cp = math.cos(self.pitch)
        offset = np.array([cp * math.sin(self.yaw), math.sin(self.pitch), cp * math.cos(self.yaw)])
        return _frozen(np.asarray(self.target, dtype=np.float64) + self.distance * offset)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors in world space; forward points from the eye to the target."""
        return self._basis

    @cached_property
    def _basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        forward = np.asarray(self.target, dtype=np.float64) - self.eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, _UP)
        right /= np.linalg.norm(right)
        return _frozen(right), _frozen(np.cross(right, forward)), _frozen(forward)

    def view_matrix(self) -> np.ndarray:
        """World -> view (4, 4); the camera looks down -Z in view space."""
        return self._view

    @cached_property
    def _view(self) -> np.ndarray:
        right, up, forward = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = right, up, -forward
        m[:3, 3] = -m[:3, :3] @ self.eye
        return _frozen(m)

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """View -> clip (4, 4), OpenGL convention (NDC depth in [-1, 1])."""
        f = 1.0 / math.tan(self.fov_y / 2.0)
        n, fa = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0], m[1, 1] = f / aspect, f
        m[2, 2], m[2, 3] = (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)
        m[3, 2] = -1.0
        return m

    def view_projection(self, size: tuple[int, int]) -> np.ndarray:
        key = (size[0], size[1])
        kept = self._view_projections.get(key)
        if kept is None:
            kept = self._view_projections[key] = _frozen(self.projection_matrix(size[0] / size[1]) @ self.view_matrix())
        return kept

    @cached_property
    def _view_projections(self) -> dict[tuple[float, float], np.ndarray]:
        return {}

    # ---- pixel <-> world ------------------------------------------------------------------

    def project(self, points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """World points (..., 3) -> (..., 3) of (u, v, view depth in metres); depth <= 0 is behind the eye."""
        p = np.asarray(points, dtype=np.float64)
        hom = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)
        clip = hom @ self.view_projection(size).T
        w = clip[..., 3]
        safe_w = np.where(np.abs(w) < 1e-12, 1e-12, w)
        u = (clip[..., 0] / safe_w + 1.0) * 0.5 * size[0]
        v = (1.0 - clip[..., 1] / safe_w) * 0.5 * size[1]
        return np.stack([u, v, w], axis=-1)

    def pixel_ray(self, u: float, v: float, size: tuple[int, int]) -> Ray:
        """The ray from the eye through image point (u, v) (pixel units, top-left origin)."""
        right, up, forward = self.basis()
        half_h = math.tan(self.fov_y / 2.0)
        x = (2.0 * u / size[0] - 1.0) * half_h * size[0] / size[1]
        y = (1.0 - 2.0 * v / size[1]) * half_h
        d = forward + x * right + y * up
        return Ray(self.eye, d / np.linalg.norm(d))

    # ---- navigation (each returns a new camera) -------------------------------------------

    def orbit(self, d_yaw: float, d_pitch: float) -> Camera:
        pitch = min(max(self.pitch + d_pitch, -_MAX_PITCH), _MAX_PITCH)
        return replace(self, yaw=self.yaw + d_yaw, pitch=pitch)

    def orbit_pixels(self, dx: float, dy: float, radians_per_pixel: float = 0.008) -> Camera:
        """Orbit by a mouse drag of (dx, dy) pixels: drag right turns the view right, drag down looks from higher."""
        return self.orbit(-dx * radians_per_pixel, dy * radians_per_pixel)

    def pan_pixels(self, dx: float, dy: float, size: tuple[int, int]) -> Camera:
        """Move the target so the point under the cursor follows a drag of (dx, dy) pixels."""
        right, up, _ = self.basis()
        metres_per_pixel = 2.0 * self.distance * math.tan(self.fov_y / 2.0) / size[1]
        target = np.asarray(self.target) + metres_per_pixel * (-dx * right + dy * up)
        return replace(self, target=tuple(float(x) for x in target))

    def zoom(self, factor: float, min_distance: float = 0.3, max_distance: float = 80.0) -> Camera:
        """Scale the distance by `factor` (< 1 moves closer), clamped to [min_distance, max_distance]."""
        return replace(self, distance=min(max(self.distance * factor, min_distance), max_distance))

    def follow(self, point: np.ndarray, smoothing: float = 0.0, keep_height: bool = True) -> Camera:
        """Move the target towards `point` (3,); smoothing in [0, 1) keeps that share of the old target.

        keep_height leaves the target's height alone, so a jumping character does not shake the view.
        """
        old = np.asarray(self.target, dtype=np.float64)
        new = old + (1.0 - smoothing) * (np.asarray(point, dtype=np.float64) - old)
        if keep_height:
            new[1] = old[1]
        return replace(self, target=tuple(float(x) for x in new))

    def framing(self, points: np.ndarray, margin: float = 1.15) -> Camera:
        """Aim at the bounding box centre of `points` (N, 3) and back off until it fits the view."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lo, hi = p.min(axis=0), p.max(axis=0)
        centre = (lo + hi) / 2.0
        radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 0.25)
        distance = margin * radius / math.sin(self.fov_y / 2.0)
        return replace(self, target=tuple(float(x) for x in centre), distance=distance)
