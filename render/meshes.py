"""Unit meshes from trimesh primitives, in the layout the instanced mesh shader expects.

Each vertex is (offset xyz, end, normal xyz): `end` (0 or 1) says which end point of the instance
segment the vertex hangs off, `offset` is its position relative to that end point for a unit
radius, in a frame whose +Z runs along the segment. An instance (a, b, r_a, r_b) then places it
at mix(a, b, end) + frame @ offset * mix(r_a, r_b, end): a capsule of any length, a sphere when
a == b, a cylinder from the cylinder mesh. Triangles are wound counter-clockwise (outwards).
"""

from __future__ import annotations

import numpy as np

VERTEX_FLOATS = 7


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


Mesh = tuple[np.ndarray, np.ndarray]  # vertices (V, 7) float32, triangle indices (T, 3) int32


def capsule_mesh(around: int = 16, rings: int = 8) -> Mesh:
    """A unit-radius capsule split at its middle, indexed (shared vertices keep the vertex count low).

    around: vertices per latitude ring; rings: trimesh's latitude count (about rings / 2 per cap).
    """
    import trimesh  # only when GL objects are built: `import render` stays light for picking-only users

    mesh = trimesh.creation.capsule(height=1.0, radius=1.0, count=[rings, around])
    v = np.asarray(mesh.vertices, dtype=np.float64)
    end = (v[:, 2] > 0.0).astype(np.float64)
    offset = v - np.stack([np.zeros_like(end), np.zeros_like(end), end - 0.5], axis=-1)
    vertices = np.concatenate([offset, end[:, None], _unit(offset)], axis=1).astype(np.float32)
    return vertices, np.asarray(mesh.faces, dtype=np.int32)


def cylinder_mesh(sections: int = 40) -> Mesh:
    """A unit-radius cylinder from end 0 to end 1 with flat caps (vertices split at the rims)."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=sections)
    corners = mesh.vertices[mesh.faces].reshape(-1, 3)
    face_n = np.repeat(mesh.face_normals, 3, axis=0)
    end = (corners[:, 2] > 0.0).astype(np.float64)
    offset = corners.copy()
    offset[:, 2] = 0.0
    is_cap = np.abs(face_n[:, 2]) > 0.9
    normal = np.where(is_cap[:, None], face_n, _unit(offset))
    vertices = np.concatenate([offset, end[:, None], normal], axis=1).astype(np.float32)
    return vertices, np.arange(len(vertices), dtype=np.int32).reshape(-1, 3)


def unit_quad() -> np.ndarray:
    """Two triangles over [0, 1]^2 as (6, 2) float32 corner coordinates."""
    return np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]], dtype=np.float32)


def fullscreen_triangle() -> np.ndarray:
    """One triangle covering NDC [-1, 1]^2: (3, 2) float32."""
    return np.array([[-1, -1], [3, -1], [-1, 3]], dtype=np.float32)
