"""The UI's persistent picture: each frame only the rectangles whose ImGui draw lists changed are
redrawn, then the picture is copied onto the window's (or the offscreen) framebuffer.

A software rasteriser pays for every pixel it blends; a whole 1280x720 UI costs it as much as the
3D view. Most frames change little (a progress bar, the viewport while DNO streams), so redrawing
only those rectangles, plus one copy (a memcpy-like blit), is most of the saving. A frame in which
nothing changed draws nothing (`present` returns False and the window does not swap).
"""

from __future__ import annotations

import moderngl
from imgui_bundle import imgui

from app.imgui_gl import DrawList, ImGuiRenderer, Rect
from render import sync

FULL_REDRAW_SHARE = 0.6  # past this share of the screen, one full redraw is cheaper than many pieces


def _touch(a: Rect, b: Rect) -> bool:
    return a[0] <= b[0] + b[2] and b[0] <= a[0] + a[2] and a[1] <= b[1] + b[3] and b[1] <= a[1] + a[3]


def _union(a: Rect, b: Rect) -> Rect:
    x1, y1 = min(a[0], b[0]), min(a[1], b[1])
    x2, y2 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return x1, y1, x2 - x1, y2 - y1


def merge(rects: list[Rect]) -> list[Rect]:
    """Rectangles with every touching pair replaced by its bounding box (so none overlap)."""
    out = [r for r in rects if r[2] > 0 and r[3] > 0]
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                if _touch(out[i], out[j]):
                    out[i] = _union(out[i], out[j])
                    del out[j]
                    merged = True
                    break
            if merged:
                break
    return out


Frame = list[tuple[int, Rect | None]]  # (digest, bounds) per draw list


def damage(prev: Frame | None, cur: Frame, size: tuple[int, int], full: float = FULL_REDRAW_SHARE) -> list[Rect]:
    """What to redraw: where a draw list changed, before and after (the whole screen if the list
    of lists changed, or if the pieces would cover more than `full` of it); [] if nothing did."""
    whole = [(0, 0, size[0], size[1])]
    if prev is None or len(prev) != len(cur):
        return whole
    rects = []
    for (d0, b0), (d1, b1) in zip(prev, cur, strict=True):
        if d0 != d1:
            rects += [b for b in (b0, b1) if b is not None]
    rects = merge(rects)
    if sum(w * h for _, _, w, h in rects) > full * size[0] * size[1]:
        return whole
    return rects


class Canvas:
    """Owns the persistent colour buffer the UI is composed in."""

    def __init__(self, ctx: moderngl.Context, gui: ImGuiRenderer) -> None:
        self.ctx, self.gui = ctx, gui
        self.size: tuple[int, int] | None = None
        self._colour: moderngl.Renderbuffer | None = None
        self.framebuffer: moderngl.Framebuffer | None = None
        self._prev: Frame | None = None
        self.redrawn = 0.0  # share of the screen the last frame redrew

    def invalidate(self) -> None:
        """Redraw everything next frame (the target lost its picture, e.g. the window was exposed)."""
        self._prev = None

    def _ensure(self, size: tuple[int, int]) -> None:
        if self.size != size:
            self.release()
            self._colour = self.ctx.renderbuffer(size, 4)
            self.framebuffer = self.ctx.framebuffer(color_attachments=[self._colour])
            self.size, self._prev = size, None

    def present(self, draw_data: imgui.ImDrawData, target: moderngl.Framebuffer,
                clear: tuple[float, float, float, float]) -> bool:
        """Bring the canvas up to date with `draw_data` and copy it onto `target`; False if nothing changed."""
        self.gui.begin()
        sx, sy = draw_data.framebuffer_scale
        size = (int(draw_data.display_size.x * sx), int(draw_data.display_size.y * sy))
        if size[0] <= 0 or size[1] <= 0:
            return False
        self._ensure(size)
        origin = (draw_data.display_pos.x, draw_data.display_pos.y)
        lists = [DrawList.grab(cmds, origin, (sx, sy), size) for cmds in draw_data.cmd_lists]
        cur = [(dl.digest(self.gui.versions), dl.bounds()) for dl in lists]
        rects = damage(self._prev, cur, size)
        self._prev = cur
        self.redrawn = sum(w * h for _, _, w, h in rects) / (size[0] * size[1])
        if not rects:
            return False
        display = (origin[0], origin[1], draw_data.display_size.x, draw_data.display_size.y)
        self.gui.draw(lists, self.framebuffer, size, rects, clear, display)
        sync.finish()  # the copy below would wait for the drawing holding the GIL; wait here without it
        self.ctx.copy_framebuffer(target, self.framebuffer)
        return True

    def release(self) -> None:
        if self.framebuffer is not None:
            self.framebuffer.release()
            self._colour.release()
        self.framebuffer = self._colour = self.size = None
