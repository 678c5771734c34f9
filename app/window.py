"""The desktop window: glfw (OpenGL 3.3 core) around `Studio`, which draws everything.

glfw callbacks become app.events records, the same ones the tests synthesise, and each loop
iteration hands the batch to `Studio.frame`. A `driver` (smoke tests, demos) may inject events and
inspect the studio every frame. High-DPI: ImGui works in window coordinates, the framebuffer is
scaled by glfw's framebuffer / window size ratio and fonts by the monitor's content scale.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

import imgui_bundle  # noqa: F401 — loads the glfw library imgui_bundle ships before pyglfw looks for one

from app import events as ev
from app.host import Host
from app.recent import Prefs, config_dir

log = logging.getLogger(__name__)
# (studio, frame number) -> extra events, or None to quit; an optional .after(studio, screen) runs after
# every drawn frame, before the buffers swap (for screenshots).
Driver = Callable[[object, int], list | None]
FRAME_S = 1 / 60
DEFAULT_SIZE = (1600, 900)  # logical px, before fitting the screen
SCREEN_SHARE = 0.9  # the window opens at most this share of the monitor's work area
MIN_SIZE = (640, 400)


class WindowUnavailable(RuntimeError):
    """No display, or glfw could not open an OpenGL 3.3 window on it."""


def display_available() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def fit_size(wanted: tuple[int, int], workarea: tuple[int, int, int, int], scale: float = 1.0) -> tuple[int, int]:
    """The window size to open: `wanted` (logical px), at most SCREEN_SHARE of the monitor's work
    area (x, y, w, h in screen px; `scale` screen px per logical px), at least MIN_SIZE if the screen has it."""
    limit = (SCREEN_SHARE * workarea[2] / scale, SCREEN_SHARE * workarea[3] / scale)
    fitted = (int(max(min(want, lim), min(low, lim))) for want, lim, low in zip(wanted, limit, MIN_SIZE, strict=True))
    return tuple(fitted)


def _place(size: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int] | None]:
    """(size fitted to the primary monitor's work area, the top-left corner that centres it there)."""
    import glfw

    monitor = glfw.get_primary_monitor()
    if not monitor:
        return size, None
    area = glfw.get_monitor_workarea(monitor)
    scale = max(glfw.get_monitor_content_scale(monitor)) or 1.0
    fitted = fit_size(size, area, scale)
    corner = (int(area[0] + (area[2] - fitted[0] * scale) / 2), int(area[1] + (area[3] - fitted[1] * scale) / 2))
    return fitted, corner


def _open_window(title: str, size: tuple[int, int]):
    import glfw

    if not display_available():
        raise WindowUnavailable("no display: neither DISPLAY nor WAYLAND_DISPLAY is set")
    if not glfw.init():
        raise WindowUnavailable("glfw could not initialise (is the display reachable?)")
    size, corner = _place(size)
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.SAMPLES, 0)  # the renderer keeps its own MSAA buffer
    glfw.window_hint(glfw.SCALE_TO_MONITOR, True)
    window = glfw.create_window(size[0], size[1], title, None, None)
    if not window:
        glfw.terminate()
        raise WindowUnavailable("glfw could not create an OpenGL 3.3 core window")
    if corner is not None:
        glfw.set_window_pos(window, *corner)
    glfw.make_context_current(window)
    glfw.swap_interval(1)
    return window


def _attach(window, queue: list) -> None:
    """Route glfw callbacks into `queue` as app.events records."""
    import glfw

    def key(_w, code, _scancode, action, _mods):
        k = ev.from_glfw_key(code)
        if k is not None and action != glfw.REPEAT:  # ImGui makes its own repeats
            queue.append(ev.Key(k, action == glfw.PRESS))

    glfw.set_cursor_pos_callback(window, lambda _w, x, y: queue.append(ev.MouseMove(x, y)))
    glfw.set_mouse_button_callback(window, lambda _w, b, a, _m: queue.append(ev.MouseButton(b, a == glfw.PRESS)))
    glfw.set_scroll_callback(window, lambda _w, dx, dy: queue.append(ev.Scroll(dx, dy)))
    glfw.set_key_callback(window, key)
    glfw.set_char_callback(window, lambda _w, c: queue.append(ev.Text(chr(c))))
    glfw.set_window_focus_callback(window, lambda _w, f: queue.append(ev.Focus(bool(f))))


def run(host: Host, size: tuple[int, int] | None = None, title: str = "DNO Studio", driver: Driver | None = None,
        ini_path: Path | None = None) -> int:
    """Open the window and run the editor until it is closed. Raises WindowUnavailable.

    size: logical px (default: the size it had when last closed, else DEFAULT_SIZE); the window
    opens at most at SCREEN_SHARE of the monitor's work area either way."""
    import glfw
    import moderngl

    from app.studio import Studio

    prefs = Prefs()
    window = _open_window(title, size or prefs.window_size() or DEFAULT_SIZE)
    try:
        ctx = moderngl.create_context(require=330)
        # Fonts and sizes scale by the monitor's content scale, except what the framebuffer scale
        # already does (macOS: window coordinates are logical, the framebuffer is 2x).
        w, _ = glfw.get_window_size(window)
        fw, _ = glfw.get_framebuffer_size(window)
        scale = max(glfw.get_window_content_scale(window)) / max(fw / max(w, 1), 1.0)
        layout = ini_path if ini_path is not None else config_dir() / "imgui.ini"
        layout.parent.mkdir(parents=True, exist_ok=True)
        studio = Studio(ctx, host, ini_path=layout, dpi_scale=scale)
        queue: list = []
        _attach(window, queue)
        glfw.set_window_refresh_callback(window, lambda _w: studio.canvas.invalidate())  # exposed: draw again
        _loop(window, ctx, studio, queue, driver)
        w, h = glfw.get_window_size(window)
        if w > 0 and h > 0:  # not minimised
            prefs.set("window", [w, h])
        studio.release()
    finally:
        host.close()
        glfw.destroy_window(window)
        glfw.terminate()
    return 0


def _loop(window, ctx, studio, queue: list, driver: Driver | None) -> None:
    import glfw

    screen = ctx.detect_framebuffer()
    last = time.perf_counter()
    n = 0
    while not glfw.window_should_close(window) and not studio.state.quit:
        # at most 60 fps even without vsync (Xvfb): the sleep gives the DNO worker the CPU and the GIL
        time.sleep(max(0.0, FRAME_S - (time.perf_counter() - last)))
        glfw.poll_events() if _animating(studio) or queue or driver else glfw.wait_events_timeout(1 / 30)
        if driver is not None:
            extra = driver(studio, n)
            if extra is None:
                break
            queue.extend(extra)
        now = time.perf_counter()
        w, h = glfw.get_window_size(window)
        fw, fh = glfw.get_framebuffer_size(window)
        if w == 0 or h == 0:  # minimised
            continue
        batch, queue[:] = list(queue), []
        studio.frame(batch, now - last, (w, h), screen, (fw / w, fh / h))
        last = now
        if studio.drawn:  # an unchanged frame is not drawn: the front buffer already shows it
            after = getattr(driver, "after", None)
            if after is not None:
                after(studio, screen)
            glfw.swap_buffers(window)
        n += 1


def _animating(studio) -> bool:
    """Whether frames must keep coming without input (playback, a running job, an export)."""
    state = studio.state
    return state.playing or state.session is None or studio.video is not None or (
        state.snap is not None and state.snap.busy) or state.messages.items != []
