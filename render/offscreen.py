"""Headless rendering: a standalone EGL context, an MSAA framebuffer, RGB read-back and PNG output."""

from __future__ import annotations

from pathlib import Path

import moderngl
import numpy as np
from PIL import Image

from render.renderer import Renderer
from render.scene import Scene


class HeadlessUnavailable(RuntimeError):
    """No OpenGL 3.3 context could be created without a display."""


def create_headless_context() -> moderngl.Context:
    """A standalone OpenGL 3.3+ context through EGL (no DISPLAY needed; Mesa llvmpipe is enough)."""
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=330)
    except Exception as exc:  # moderngl raises plain Exception subclasses that vary by backend
        raise HeadlessUnavailable(
            f"could not create a headless EGL OpenGL 3.3 context ({exc}); install Mesa's EGL "
            "(e.g. apt-get install libegl1 libgl1-mesa-dri) or run with a display") from exc


class OffscreenTarget:
    """An offscreen colour + depth framebuffer of `size` (width, height), read back as RGB.

    It has one sample per pixel: the Renderer keeps its own MSAA buffer for what needs it. With
    texture=True the colour attachment is a texture (linear filtering), so a GUI can show it.
    """

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], texture: bool = False) -> None:
        self.ctx, self.size = ctx, (int(size[0]), int(size[1]))
        self.colour = ctx.texture(self.size, 4) if texture else ctx.renderbuffer(self.size, 4)
        if texture:
            self.colour.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.depth = ctx.depth_renderbuffer(self.size)
        self.framebuffer = ctx.framebuffer(color_attachments=[self.colour], depth_attachment=self.depth)

    def read_rgb(self) -> np.ndarray:
        """The framebuffer as (H, W, 3) uint8, top row first."""
        raw = self.framebuffer.read(components=3, alignment=1)
        return np.frombuffer(raw, dtype=np.uint8).reshape(self.size[1], self.size[0], 3)[::-1].copy()

    def release(self) -> None:
        for obj in (self.framebuffer, self.colour, self.depth):
            obj.release()


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image; parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(path)
    return path


class OffscreenSurface:
    """A headless context (its own, or a borrowed `ctx`) and an offscreen target of `size`, released
    together; what draws into it (`_release_drawers`) is the subclass's. A context manager."""

    def __init__(self, size: tuple[int, int], ctx: moderngl.Context | None = None) -> None:
        self._own_ctx = ctx is None
        self.ctx = ctx if ctx is not None else create_headless_context()
        with self.ctx:
            self.target = OffscreenTarget(self.ctx, size)

    def read_rgb(self) -> np.ndarray:
        """The target as (H, W, 3) uint8, top row first."""
        with self.ctx:
            return self.target.read_rgb()

    def _release_drawers(self) -> None:
        """Release the GL objects of what draws into the target (the context is current)."""

    def release(self) -> None:
        with self.ctx:
            self._release_drawers()
            self.target.release()
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> OffscreenSurface:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class HeadlessRenderer(OffscreenSurface):
    """Context + renderer + offscreen target in one object, for scripts, tests and benchmarks.

    >>> with HeadlessRenderer((1280, 720)) as hr:
    ...     rgb = hr.render(scene)
    """

    def __init__(self, size: tuple[int, int], samples: int = 4, ctx: moderngl.Context | None = None) -> None:
        super().__init__(size, ctx)
        self.renderer = Renderer(self.ctx, samples)

    @property
    def size(self) -> tuple[int, int]:
        return self.target.size

    def draw(self, scene: Scene) -> None:
        """Draw without reading back (what a frame costs on screen)."""
        with self.ctx:  # current for the call, even if another context was made current meanwhile
            self.renderer.render(scene, self.target.framebuffer, self.size)

    def render(self, scene: Scene) -> np.ndarray:
        """Draw and read back: (H, W, 3) uint8."""
        with self.ctx:
            self.renderer.render(scene, self.target.framebuffer, self.size)
            return self.target.read_rgb()

    def _release_drawers(self) -> None:
        self.renderer.release()
