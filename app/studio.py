"""The editor, independent of where it is shown: one `frame()` call turns a batch of input events
into a drawn UI frame on any moderngl framebuffer (a glfw window's, or an offscreen one in tests,
benchmarks and screenshots). The window and the headless target run exactly this code.

Per frame: feed events to ImGui -> poll the session's newest snapshot -> advance playback ->
build panels (each a function of the app state) -> viewport: input, scene, 3D render into its
texture -> ImGui draw data onto the framebuffer. Nothing here waits for torch.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from pathlib import Path

import moderngl
from imgui_bundle import imgui, implot

from app import theme
from app.canvas import Canvas
from app.console import Console
from app.events import Event, feed
from app.exports import VideoExport
from app.host import Host
from app.imgui_gl import ImGuiRenderer
from app.messages import readable
from app.panels import layout
from app.panels.common import guarded
from app.panels.console import ConsolePanel
from app.panels.viewport import ViewportPanel
from app.recent import RecentFiles
from app.state import AppState
from render import Renderer

log = logging.getLogger(__name__)


class Studio:
    """The whole editor on one GL context. Call `release()` before the context goes away.

    ini_path: where ImGui keeps the window layout (None: not saved, the default layout every time).
    """

    def __init__(self, ctx: moderngl.Context, host: Host, ini_path: Path | None = None,
                 dpi_scale: float = 1.0) -> None:
        self.ctx = ctx
        self.imgui_ctx = imgui.create_context()
        self.implot_ctx = implot.create_context()
        io = imgui.get_io()
        io.config_flags |= imgui.ConfigFlags_.docking_enable.value
        io.set_ini_filename(str(ini_path) if ini_path else "")
        io.config_error_recovery_enable_assert = False  # a panel that raises is unwound (app.panels.common)
        io.config_error_recovery_enable_tooltip = False  # ... and reported as a message instead
        self.first_layout = ini_path is None or not Path(ini_path).exists()
        theme.apply(dpi_scale)
        self.gui = ImGuiRenderer(ctx)
        self.canvas = Canvas(ctx, self.gui)
        self.renderer = Renderer(ctx)
        self.state = AppState(host)
        self.console = Console({"app": self.state})
        self.console_panel = ConsolePanel(self.console)
        host.on_session(lambda s: self.console.bind(s=s, session=s))
        self.viewport = ViewportPanel(ctx, self.renderer, self.gui)
        self.recent = RecentFiles()
        self.video: VideoExport | None = None
        self.frames = 0
        self.frame_ms = 0.0  # the last frame's CPU time, shown in the menu bar
        self.shown_ms, self._shown_at = 0.0, 0.0
        self.drawn = False  # whether the last frame changed the framebuffer (else: nothing to present)

    def start_video(self, path: Path) -> None:
        if self.video is not None:
            raise RuntimeError("an MP4 export is already running; wait for it to finish")
        self.video = VideoExport(self.renderer, self.state, path)

    def step_jobs(self) -> None:
        """Advance long GUI-side jobs (MP4 export) by a slice each frame."""
        if self.video is not None:
            try:
                done = self.video.step()
            except Exception as e:  # noqa: BLE001 — a failed export is a message
                self.video.close()
                self.video, done = None, False
                self.state.messages.error(readable("export MP4", e))
            if done:
                self.state.messages.info(f"Export MP4: wrote {self.video.path}")
                self.video = None

    def frame(self, events: Iterable[Event], dt: float, window_size: tuple[int, int],
              framebuffer: moderngl.Framebuffer, fb_scale: tuple[float, float] = (1.0, 1.0)) -> None:
        """Run one UI frame: events in, pixels out on `framebuffer` (window_size in logical pixels)."""
        start = time.perf_counter()
        imgui.set_current_context(self.imgui_ctx)
        implot.set_current_context(self.implot_ctx)
        io = imgui.get_io()
        feed(events, io)
        io.display_size = (float(window_size[0]), float(window_size[1]))
        io.display_framebuffer_scale = fb_scale
        io.delta_time = max(float(dt), 1e-4)
        state = self.state
        state.poll()
        state.advance(dt)
        state.messages.expire(hold=state.panels.get("messages hovered", False))
        imgui.new_frame()
        first = self.frames == 0 and self.first_layout
        guarded(state, "drawing the UI", lambda: layout.draw(self, first))
        imgui.render()
        self.drawn = self.canvas.present(imgui.get_draw_data(), framebuffer, theme.CLEAR)
        self.frames += 1
        self.frame_ms = 1000.0 * (time.perf_counter() - start)
        if start - self._shown_at > 0.5:  # the menu bar's figure changes twice a second, not every frame
            self.shown_ms, self._shown_at = self.frame_ms, start

    def release(self) -> None:
        imgui.set_current_context(self.imgui_ctx)
        self.viewport.release()
        self.canvas.release()
        self.gui.release()
        self.renderer.release()
        implot.destroy_context(self.implot_ctx)
        imgui.destroy_context(self.imgui_ctx)
