"""PNG and MP4 export of the viewport, rendered on the GUI's GL context.

A video renders a few frames per UI frame (`VideoExport.step`), so the editor stays responsive.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from app.scene import build_scene
from app.state import AppState
from render import OffscreenTarget, Renderer, save_png
from render.video import Mp4Writer

EXPORT_SIZE = (1280, 720)


def render_frame(renderer: Renderer, target: OffscreenTarget, state: AppState, frame: int) -> np.ndarray:
    """The viewport's scene at `frame` (handles hidden), as (H, W, 3) uint8."""
    saved_head, saved_view = state.playhead, state.view
    try:
        state.playhead = float(frame)
        state.view = replace(state.view, handles=False)
        scene = build_scene(state)
    finally:
        state.playhead, state.view = saved_head, saved_view
    renderer.render(scene, target.framebuffer, target.size)
    return target.read_rgb()


def export_png(renderer: Renderer, state: AppState, path: Path, size: tuple[int, int] = EXPORT_SIZE) -> Path:
    with renderer.ctx:  # current even when called between UI frames (scripts, tests)
        target = OffscreenTarget(renderer.ctx, size)
        try:
            return save_png(path, render_frame(renderer, target, state, state.frame))
        finally:
            target.release()


class VideoExport:
    """Writes the selected range (or the whole motion) as H.264 MP4, a few frames per call to step()."""

    PER_STEP = 3

    def __init__(self, renderer: Renderer, state: AppState, path: Path, size: tuple[int, int] = EXPORT_SIZE) -> None:
        self.renderer, self.state, self.path = renderer, state, Path(path)
        first, last = state.edit_frames()
        self.frames = list(range(first, last + 1))
        self.done = 0
        with renderer.ctx:
            self.target = OffscreenTarget(renderer.ctx, size)
        self.writer: Mp4Writer | None = Mp4Writer(self.path, state.rig.fps)

    @property
    def progress(self) -> float:
        return self.done / max(len(self.frames), 1)

    def step(self) -> bool:
        """Render and write the next few frames; returns True when finished (and closed)."""
        with self.renderer.ctx:
            for f in self.frames[self.done:self.done + self.PER_STEP]:
                self.writer.append(render_frame(self.renderer, self.target, self.state, f))
                self.done += 1
        if self.done >= len(self.frames):
            self.close()
            return True
        return False

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with self.renderer.ctx:
                self.target.release()
            self.writer = None
