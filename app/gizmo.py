"""The ImGuizmo translate gizmo on the selected joint: axis- and plane-constrained drags.

While the gizmo is held, its matrix is the app's own (starting at the joint), not the streamed
pose, so it does not jump as the optimisation moves the joint; every change becomes a drag
target, exactly like a drag on the camera-facing plane.
"""

from __future__ import annotations

import numpy as np
from imgui_bundle import imguizmo

from app.state import AppState

G = imguizmo.im_guizmo


def _m16(m: np.ndarray) -> G.Matrix16:
    return G.Matrix16(np.asarray(m, dtype=np.float64).T.reshape(-1).tolist())  # column-major, as GL


class Gizmo:
    def __init__(self) -> None:
        self.matrix: np.ndarray | None = None  # (4, 4) while held
        self.frame = 0

    def draw(self, state: AppState, origin: tuple[float, float], size: tuple[float, float],
             px: tuple[int, int]) -> bool:
        """Draw and operate the gizmo over the viewport image; True if it has the mouse."""
        G.begin_frame()
        pose = state.pose
        if not state.view.gizmo or state.selected is None or pose is None or state.tool != "drag":
            self.matrix = None
            return False
        G.set_drawlist()
        G.set_rect(origin[0], origin[1], size[0], size[1])
        G.set_orthographic(False)
        cam = state.camera
        m = np.eye(4)
        m[:3, 3] = pose[state.selected]
        held = G.is_using() and self.matrix is not None
        obj = _m16(self.matrix if held else m)
        changed = G.manipulate(_m16(cam.view_matrix()), _m16(cam.projection_matrix(px[0] / px[1])),
                               G.OPERATION.translate, G.MODE.world, obj)
        if G.is_using():
            if self.matrix is None:
                self.frame = state.frame
            self.matrix = np.asarray(obj.values, dtype=np.float64).reshape(4, 4).T
            if changed:
                to = tuple(float(v) for v in self.matrix[:3, 3])
                state.act("drag", state.session.drag, state.selected, self.frame, to)
        else:
            self.matrix = None
        return bool(G.is_over() or G.is_using())
