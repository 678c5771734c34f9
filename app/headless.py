"""The whole editor on an offscreen EGL framebuffer: for tests, benchmarks and README screenshots.

    with HeadlessStudio(Host.ready(session, default=DEFAULT_MOTION)) as hs:
        hs.settle()                                  # frames until the session is idle
        x, y = hs.joint_xy("right_wrist")            # where a handle is on screen
        hs.play(events.drag((x, y), (x + 40, y - 60)))
        save_png("ui.png", hs.read_rgb())

Every frame goes through `Studio.frame`, the same code the glfw window runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence

import moderngl
import numpy as np

from app.events import Event, MouseMove
from app.host import Host
from app.studio import Studio
from render.offscreen import OffscreenSurface


class HeadlessStudio(OffscreenSurface):
    """A Studio drawing into an offscreen target: `size` logical pixels, `scale` framebuffer pixels
    per logical pixel (2 acts like a high-DPI display whose window coordinates are logical)."""

    def __init__(self, host: Host, size: tuple[int, int] = (1280, 720), ctx: moderngl.Context | None = None,
                 scale: float = 1.0) -> None:
        self.size = (int(size[0]), int(size[1]))
        self.scale = float(scale)
        self.host = host
        super().__init__((round(self.size[0] * scale), round(self.size[1] * scale)), ctx)
        with self.ctx:
            self.studio = Studio(self.ctx, host)
        self.dt = 1.0 / 60.0

    @property
    def state(self):
        return self.studio.state

    def frame(self, events: Iterable[Event] = (), dt: float | None = None) -> None:
        with self.ctx:
            self.studio.frame(list(events), self.dt if dt is None else dt, self.size, self.target.framebuffer,
                              (self.scale, self.scale))

    def play(self, frames: Sequence[Sequence[Event]], then: int = 1) -> None:
        """One UI frame per element of `frames` (see app.events.click / drag / chord), then `then` idle frames."""
        for events in frames:
            self.frame(events)
        for _ in range(then):
            self.frame()

    def settle(self, timeout: float = 60.0, min_frames: int = 2) -> None:
        """Run frames until the session exists, is idle and the UI has seen its last snapshot."""
        end = time.monotonic() + timeout
        for _ in range(min_frames):
            self.frame()
        while time.monotonic() < end:
            s = self.host.session
            if s is not None and not s.busy:
                self.frame()
                if s.snapshot().version == getattr(self.state.snap, "version", None) and not s.busy:
                    return
            elif self.host.error:
                raise RuntimeError(self.host.error)
            else:
                self.frame()
                time.sleep(0.01)
        raise TimeoutError(f"the session is still busy after {timeout} s")

    # --- where things are on screen -------------------------------------------------------------

    def world_xy(self, point: np.ndarray) -> tuple[float, float]:
        """Window coordinates (logical px) of a world point (3,) in the viewport."""
        vp = self.studio.viewport
        uvw = self.state.camera.project(np.asarray(point, dtype=np.float64), vp.px)
        return vp.origin[0] + uvw[0] / vp.scale[0], vp.origin[1] + uvw[1] / vp.scale[1]

    def joint_xy(self, joint: str | int) -> tuple[float, float]:
        j = self.state.rig.index(joint) if isinstance(joint, str) else int(joint)
        return self.world_xy(self.state.pose[j])

    def viewport_centre(self) -> tuple[float, float]:
        vp = self.studio.viewport
        w, h = vp.px
        return vp.origin[0] + w / 2 / vp.scale[0], vp.origin[1] + h / 2 / vp.scale[1]

    def hover(self, x: float, y: float, frames: int = 2) -> None:
        for _ in range(frames):
            self.frame([MouseMove(x, y)])

    def _release_drawers(self) -> None:
        self.studio.release()
