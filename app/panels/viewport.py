"""The Viewport panel: a tool bar, the 3D view (rendered into a texture ImGui shows as an image),
the mouse handling of app.viewport_controller over it, and a status overlay."""

from __future__ import annotations

import math
import time

import moderngl
import numpy as np
from imgui_bundle import imgui

from app import theme
from app.gizmo import Gizmo
from app.imgui_gl import ImGuiRenderer
from app.panels.common import Row, button_width, checkbox_width, record, steps_text, tip
from app.panels.optimizer import job_progress
from app.scene import build_scene
from app.shortcuts import shortcut, toggle_pin
from app.state import AppState
from app.viewport_controller import PICK_RADIUS_PX, Pointer, ViewportController, frame_character
from render import OffscreenTarget, Renderer, sync

TOOLS = (("drag", "Drag"), ("path", "Path"), ("obstacle", "Obstacle"))
TOOL_HINTS = {
    "drag": "Drag a joint handle to move it at this frame; left-drag empty space orbits, Shift pans, wheel zooms.",
    "path": "Press and drag on the ground to draw the root path over the selected frames (right-drag orbits).",
    "obstacle": "Click the ground to place an obstacle (drag to size it), then the Drag tool is back; Shift+click "
                "keeps the tool for another. Drag an obstacle to move it; above the horizon, drag orbits.",
}
INTERACTIVE_SCALE = 0.7  # the share of its size a changing view renders at: llvmpipe pays per pixel
SETTLE_S = 0.25  # still this long, the view renders once more at full size
STREAM_INTERVAL_S = 1 / 30  # a streamed step alone re-renders at most this often: the worker gets the CPU
_BUTTONS = (imgui.ButtonFlags_.mouse_button_left | imgui.ButtonFlags_.mouse_button_right
            | imgui.ButtonFlags_.mouse_button_middle)


class ViewportPanel:
    """Owns the viewport's render target and its mouse controller."""

    def __init__(self, ctx: moderngl.Context, renderer: Renderer, gui: ImGuiRenderer) -> None:
        self.ctx, self.renderer, self.gui = ctx, renderer, gui
        self.controller = ViewportController()
        self.gizmo = Gizmo()
        self._gizmo_hot = False  # the gizmo had the mouse last frame
        self.targets: dict[tuple[int, int], OffscreenTarget] = {}  # full size and the interactive one
        self.target: OffscreenTarget | None = None  # the one shown
        self.px = (16, 16)  # the viewport's size in framebuffer pixels: projections and picking use it
        self.origin = (0.0, 0.0)  # where the image was drawn (logical px), for tests and screenshots
        self.scale = (1.0, 1.0)
        self.version = 0  # counts 3D renders
        self._key: tuple | None = None
        self._rendered_at = 0.0
        self._camera, self._camera_moved = None, 0.0
        self.tooltip: str | None = None  # the hovered handle's tooltip this frame

    def _ensure(self, size: tuple[int, int], full: tuple[int, int]) -> OffscreenTarget:
        if size not in self.targets:
            for key in [k for k in self.targets if k not in (size, full)]:  # a resize: drop the old sizes
                self.gui.textures.pop(self.targets[key].colour.glo, None)
                self.targets.pop(key).release()
            self.targets[size] = OffscreenTarget(self.ctx, size, texture=True)
            self.gui.register(self.targets[size].colour)
        t = self.targets[size]
        t.colour.filter = (moderngl.NEAREST, moderngl.NEAREST) if size == full else (moderngl.LINEAR, moderngl.LINEAR)
        return t

    def interactive(self, state: AppState) -> bool:
        """Whether the view is changing continuously now (then it renders at INTERACTIVE_SCALE)."""
        now = time.monotonic()
        if state.camera != self._camera:
            self._camera, self._camera_moved = state.camera, now
        busy = state.snap is not None and state.snap.busy
        return (self.controller.gesture is not None or self.gizmo.matrix is not None or state.playing or busy
                or now - self._camera_moved < SETTLE_S)

    def draw(self, state: AppState) -> None:
        """The panel body (inside its ImGui window)."""
        toolbar(state)
        avail = imgui.get_content_region_avail()
        w, h = max(int(avail.x), 16), max(int(avail.y), 16)
        sx, sy = imgui.get_io().display_framebuffer_scale
        self.scale = (sx, sy)
        px = (max(int(w * sx), 16), max(int(h * sy), 16))
        self.px = px
        k = INTERACTIVE_SCALE if self.interactive(state) and state.view.adaptive else 1.0
        size = (max(int(px[0] * k), 16), max(int(px[1] * k), 16))
        target = self.target = self._ensure(size, px)
        origin = imgui.get_cursor_screen_pos()
        self.origin = (origin.x, origin.y)
        imgui.image(imgui.ImTextureRef(target.colour.glo), (w, h), (0, 1), (1, 0))  # GL rows are bottom-up
        record(state, "viewport image")
        # The viewport takes the mouse with an invisible button, except while the gizmo has it:
        # ImGuizmo only activates when no ImGui item is hovered (this frame or the last).
        hovered = False
        gizmo_has_it = self._gizmo_hot and not self._over_selected(state)  # the handle itself is a handle drag
        if not (gizmo_has_it and self.controller.gesture is None):
            imgui.set_cursor_screen_pos(origin)
            imgui.invisible_button("##viewport", (w, h), _BUTTONS)
            hovered = imgui.is_item_hovered()
        self._gizmo_hot = self.gizmo.draw(state, self.origin, (w, h), px)
        self.controller.update(Pointer.from_imgui(self.origin, px, self.scale, hovered), state)
        self.tooltip = handle_tooltip(state, hovered and self.controller.gesture is None)
        follow(state)
        key = scene_key(state, size)
        if key != self._key and not self._stream_wait(state, key):  # most frames show the same scene
            self.renderer.render(build_scene(state, size[0] / px[0] * sx), target.framebuffer, size)
            sync.finish()  # wait for the pixels here, where the worker thread can run meanwhile
            self._key, self._rendered_at = key, time.monotonic()
            self.version += 1
            self.gui.touch(target.colour.glo)
        overlay(state, self.origin, (w, h))

    def _over_selected(self, state: AppState) -> bool:
        """Whether the mouse is on the selected joint's handle (where the gizmo's centre also is): a press
        there drags the joint like any handle, also when a text field had the keyboard (ImGuizmo
        then ignores the click)."""
        pose, io = state.pose, imgui.get_io()
        if state.selected is None or pose is None or not state.view.handles:
            return False
        u, v, _ = state.camera.project(np.asarray(pose[state.selected], dtype=np.float64), self.px)
        mouse_u = (io.mouse_pos.x - self.origin[0]) * self.scale[0]
        mouse_v = (io.mouse_pos.y - self.origin[1]) * self.scale[1]
        return math.hypot(mouse_u - u, mouse_v - v) <= PICK_RADIUS_PX * self.scale[0]

    def _stream_wait(self, state: AppState, key: tuple) -> bool:
        """Whether to skip rendering `key` for now: only the streamed snapshot changed (a new
        optimisation step) and the last render is younger than STREAM_INTERVAL_S."""
        busy = state.snap is not None and state.snap.busy
        only_step = self._key is not None and key[0] == self._key[0]
        return busy and only_step and time.monotonic() - self._rendered_at < STREAM_INTERVAL_S

    def release(self) -> None:
        for t in self.targets.values():
            t.release()
        self.targets.clear()
        self.target = None


def handle_tooltip(state: AppState, show: bool) -> str | None:
    """Name the joint under the cursor (when no gesture runs); returns the tooltip shown."""
    if not show or state.hovered is None or state.rig is None:
        return None
    name = state.rig.joint_names[state.hovered]
    imgui.set_tooltip(name)
    return name


def scene_key(state: AppState, size: tuple[int, int]) -> tuple[tuple, int | None]:
    """Everything build_scene reads, as (all but the session's snapshot, the snapshot's version):
    equal keys give equal scenes."""
    draft = state.draft_path
    view = (size, state.frame, state.camera, repr(state.view), state.hovered, state.selected, id(state.ghost),
            None if draft is None else (len(draft), draft[-1].tobytes()), state.draft_obstacle)
    return view, getattr(state.snap, "version", None)


def follow(state: AppState) -> None:
    pose = state.pose
    if state.view.follow and pose is not None:
        root = pose[0]  # joint 0 is the root (a rig lists parents first)
        state.camera = state.camera.follow(np.array([root[0], 0.0, root[2]]), smoothing=0.8)


TOGGLES = (("ghost", "Ghost", "The motion before the running / last edit, as a ghost"),
           ("onion", "Onion skins", "Poses a few frames before and after this one"),
           ("motion_paths", "Motion paths", "The paths of the hands and feet"),
           ("gizmo", "Gizmo", "A translate gizmo on the selected joint, for moves along one axis or plane"),
           ("follow", "Follow", "The camera follows the character"))


def toolbar(state: AppState) -> None:
    """Tools, view toggles, Frame and Pin; the row wraps when the viewport is narrow."""
    row = Row()
    for name, label in TOOLS:
        row.next(button_width(label))
        active = state.tool == name
        if active:
            imgui.push_style_color(imgui.Col_.button, imgui.ImVec4(0.30, 0.44, 0.70, 1.0))
        if imgui.button(f"{label}##tool"):
            state.tool = name
        if active:
            imgui.pop_style_color()
        record(state, f"toolbar {label}")
        tip(f"{TOOL_HINTS[name]}  [{shortcut('tool ' + name)}]")
    v = state.view
    for i, (name, label, hint) in enumerate(TOGGLES):
        row.next(checkbox_width(label), 18.0 if i == 0 else -1.0)
        changed, on = imgui.checkbox(label, getattr(v, name))
        if changed:
            setattr(v, name, on)
        record(state, f"toolbar {label}")
        tip(hint)
    row.next(button_width("Frame"), 18.0)
    if imgui.button("Frame"):
        frame_character(state)
    record(state, "toolbar Frame")
    tip(f"Aim the camera at the character [{shortcut('frame')}]")
    row.next(button_width("Pin"))
    imgui.begin_disabled(state.selected is None)
    if imgui.button("Pin"):
        toggle_pin(state)
    imgui.end_disabled()
    record(state, "toolbar Pin")
    tip(f"Pin / unpin the selected joint where it is at this frame [{shortcut('pin')}]")


def _text(dl: imgui.ImDrawList, pos: tuple[float, float], text: str, colour=(1, 1, 1, 0.92)) -> None:
    shadow = imgui.get_color_u32(imgui.ImVec4(0, 0, 0, 0.6))
    dl.add_text(imgui.ImVec2(pos[0] + 1, pos[1] + 1), shadow, text)
    dl.add_text(imgui.ImVec2(*pos), imgui.get_color_u32(imgui.ImVec4(*colour)), text)


def overlay(state: AppState, origin: tuple[float, float], size: tuple[int, int]) -> None:
    """Frame and tool in the corner, the running job at the bottom, loading / failure in the middle."""
    dl = imgui.get_window_draw_list()
    x, y = origin
    line = imgui.get_text_line_height_with_spacing()
    if state.session is None:
        host = state.host
        text = host.error or f"DNO Studio - {host.status}"
        width = imgui.calc_text_size(text).x
        _text(dl, (x + (size[0] - width) / 2, y + size[1] / 2), text, theme.BAD if host.error else theme.MUTED)
        return
    joint = f"  -  {state.rig.joint_names[state.selected]}" if state.selected is not None else ""
    tool = (1, 1, 1, 0.92) if state.tool == "drag" else theme.ACCENT  # a tool other than Drag stands out
    _text(dl, (x + 10, y + 8), f"frame {state.frame} / {max(state.frames - 1, 0)}   {state.tool} tool{joint}", tool)
    snap, r, status = state.snap, state.result, None
    if snap is not None and snap.busy:
        status, colour = f"optimising: {snap.job}   {job_progress(state)[1]}", theme.ACCENT
    elif r is not None and r.objective_cm is not None:
        status = f"{r.job}: {r.objective_cm:.2f} cm after {steps_text(r.steps)} ({r.seconds:.1f} s)"
        colour = theme.MUTED
    if status is not None:
        top = y + size[1] - line - 6
        _text(dl, (x + 10, top), status, colour)
        state.rects["viewport status"] = (x + 10, top, x + 10 + imgui.calc_text_size(status).x, top + line)
