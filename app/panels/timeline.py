"""The Timeline panel: transport (play/pause, step, loop, speed), the frame counter, and a strip to
scrub (drag), select a range (Shift+drag; right-click clears) and see where constraints act. The
strip zooms (wheel, about the mouse) and scrolls (Shift+wheel, or following the playhead) over takes
of thousands of frames; its numbers are the shown motion's frames (a take's: the file's own)."""

from __future__ import annotations

from dataclasses import dataclass

from imgui_bundle import imgui

from app import theme
from app.panels.common import Row, button_width, checkbox_width, label_width, record, tip
from app.shortcuts import shortcut, toggle_play
from app.state import AppState

STRIP_PX = 64.0  # at most; less when the panel is short
MIN_STRIP_PX = 30.0
MIN_SPAN_FRAMES = 20.0  # the closest zoom shows this many frames
ZOOM_PER_NOTCH = 0.8  # a wheel notch shows this fraction of the frames it showed


@dataclass
class View:
    """The frames the strip shows: [first, first + span) of a motion of n frames."""

    first: float = 0.0
    span: float = 0.0
    n: int = 0

    def fit(self, n: int) -> View:
        """Kept inside 0..n (the whole motion when it changed length or was never zoomed)."""
        if n != self.n or self.span <= 0:
            self.first, self.span, self.n = 0.0, float(max(n, 1)), n
        self.span = min(max(self.span, min(MIN_SPAN_FRAMES, n)), max(n, 1))
        self.first = min(max(self.first, 0.0), max(n - self.span, 0.0))
        return self

    def zoom(self, notches: float, at: float) -> None:
        """Zoom by wheel `notches` (up: in) keeping frame `at` under the mouse."""
        span = self.span * ZOOM_PER_NOTCH ** notches
        self.first = at - (at - self.first) * span / self.span
        self.span = span
        self.fit(self.n)

    def follow(self, frame: int) -> None:
        """Scroll so that `frame` is shown (a page at a time, as playback moves on)."""
        if not self.first <= frame < self.first + self.span:
            self.first = frame - 0.1 * self.span
            self.fit(self.n)


def view_of(state: AppState) -> View:
    """The strip's view of `state`'s motion (kept on the state between frames)."""
    view = getattr(state, "timeline_view", None)
    if view is None:
        view = state.timeline_view = View()
    return view.fit(state.frames)


def draw(state: AppState) -> None:
    transport(state)
    strip(state)


STEP_BUTTONS = (("|<", "First frame (of the range) [Home]"), ("<", "Previous frame [Left]"),
                ("Play", ""), (">", "Next frame [Right]"), (">|", "Last frame (of the range) [End]"))
PLAY_PX = 62.0  # "Play" and "Pause" share one width, so the row does not jump


def transport(state: AppState) -> None:
    """Transport, loop, speed, the frame counter and the range; wraps when the panel is narrow."""
    n, row = state.frames, Row()
    imgui.begin_disabled(n < 2)
    for label, hint in STEP_BUTTONS:
        row.next(PLAY_PX if label == "Play" else button_width(label))
        if label == "Play":
            if imgui.button("Pause" if state.playing else "Play", (PLAY_PX, 0)):
                toggle_play(state)
            hint = f"Play / pause [{shortcut('play')}]"
        elif imgui.button(label):
            state.playing = False
            first, last = state.edit_frames()
            state.set_frame({"|<": first, "<": state.frame - 1, ">": state.frame + 1, ">|": last}[label])
        record(state, f"timeline {label}")
        tip(hint)
    imgui.end_disabled()
    row.next(checkbox_width("Loop"), 16.0)
    _, state.loop = imgui.checkbox("Loop", state.loop)
    record(state, "timeline Loop")
    row.next(110 + imgui.get_style().item_inner_spacing.x + label_width("Speed"))
    imgui.set_next_item_width(110)
    _, state.speed = imgui.slider_float("Speed", state.speed, 0.1, 2.0, "%.2fx")
    record(state, "timeline Speed")
    counter = f"Frame {state.frame:3d} / {max(n - 1, 0)}   {state.seconds:5.2f} s"
    row.next(label_width(counter), 16.0)
    imgui.text(counter)
    record(state, "timeline counter")
    range_controls(state, row)


def range_controls(state: AppState, row: Row) -> None:
    n = state.frames
    a, b = state.range if state.range is not None else (0, max(n - 1, 0))
    row.next(150 + imgui.get_style().item_inner_spacing.x + label_width("Range"), 16.0)
    imgui.set_next_item_width(150)
    changed, a, b = imgui.drag_int_range2("Range", a, b, 0.5, 0, max(n - 1, 0))
    if changed and n:
        state.range = (min(a, b), max(a, b))
    record(state, "timeline Range")
    tip("The frames a root path covers (and drags or pins hold over, if enabled). Shift+drag on the strip.")
    row.next(button_width("Clear"))
    imgui.begin_disabled(state.range is None)
    if imgui.small_button("Clear"):
        state.range = None
    imgui.end_disabled()
    record(state, "timeline Clear")
    row.next(checkbox_width("Hold over range"))
    _, state.hold_range = imgui.checkbox("Hold over range", state.hold_range)
    record(state, "timeline Hold over range")
    tip("Drags and pins hold the joint over the whole selected range instead of one frame")


def _x(frame: float, left: float, width: float, view: View) -> float:
    return left + (frame - view.first + 0.5) * width / view.span


def _frame_at(x: float, left: float, width: float, view: View) -> int:
    return int(min(max(view.first + (x - left) / max(width, 1.0) * view.span, 0), view.n - 1))


def strip(state: AppState) -> None:
    n = state.frames
    pos = imgui.get_cursor_screen_pos()
    avail = imgui.get_content_region_avail()
    width, height = max(avail.x, 50.0), min(max(avail.y, MIN_STRIP_PX), STRIP_PX)
    imgui.invisible_button("##timeline", (width, height),
                           imgui.ButtonFlags_.mouse_button_left | imgui.ButtonFlags_.mouse_button_right)
    if n == 0:
        return
    view = view_of(state)
    _interact(state, pos.x, width, view)
    if state.playing:
        view.follow(state.frame)
    dl = imgui.get_window_draw_list()
    left, top = pos.x, pos.y
    col = lambda rgba: imgui.get_color_u32(imgui.ImVec4(*rgba))  # noqa: E731
    bottom = top + height
    dl.push_clip_rect(imgui.ImVec2(left, top), imgui.ImVec2(left + width, bottom), True)
    dl.add_rect_filled(imgui.ImVec2(left, top), imgui.ImVec2(left + width, bottom), col((0.1, 0.11, 0.13, 1)), 3)
    if state.range is not None:
        a, b = state.range
        dl.add_rect_filled(imgui.ImVec2(_x(a - 0.5, left, width, view), top),
                           imgui.ImVec2(_x(b + 0.5, left, width, view), bottom), col((1.0, 0.55, 0.2, 0.18)))
    last = _ticks(dl, col, left, top, bottom, width, view)
    if last is not None:
        state.rects["timeline last number"] = last
    _markers(state, dl, col, left, top + min(20.0, height - 12), width, view)
    x = _x(state.frame, left, width, view)
    dl.add_line(imgui.ImVec2(x, top), imgui.ImVec2(x, bottom), col(theme.ACCENT), 2.0)
    label = str(state.frame)
    tw = imgui.calc_text_size(label).x
    dl.add_rect_filled(imgui.ImVec2(x - tw / 2 - 4, top), imgui.ImVec2(x + tw / 2 + 4, top + 17), col(theme.ACCENT), 3)
    dl.add_text(imgui.ImVec2(x - tw / 2, top + 1), col((0.05, 0.05, 0.05, 1)), label)
    dl.pop_clip_rect()


def _interact(state: AppState, left: float, width: float, view: View) -> None:
    io = imgui.get_io()
    if imgui.is_item_hovered() and (io.mouse_wheel or io.mouse_wheel_h):
        if io.key_shift or io.mouse_wheel_h:  # scroll by a tenth of the view per notch
            view.first -= (io.mouse_wheel or io.mouse_wheel_h) * 0.1 * view.span
            view.fit(view.n)
        else:
            view.zoom(io.mouse_wheel, view.first + (io.mouse_pos.x - left) / max(width, 1.0) * view.span)
    if imgui.is_item_active() and imgui.is_mouse_down(0):
        f = _frame_at(io.mouse_pos.x, left, width, view)
        if io.key_shift:
            pressed_at = io.mouse_pos.x - imgui.get_mouse_drag_delta(0, 0.0).x  # where the drag began
            start = _frame_at(pressed_at, left, width, view)
            state.range = (min(start, f), max(start, f))
        else:
            state.playing = False
            state.set_frame(f)
    if imgui.is_item_hovered() and imgui.is_mouse_clicked(1):
        state.range = None
    if imgui.is_item_hovered():
        imgui.set_tooltip(f"frame {_frame_at(io.mouse_pos.x, left, width, view)}: drag to scrub, "
                          "Shift+drag to select a range, right-click to clear it, wheel to zoom, Shift+wheel to scroll")


def _ticks(dl, col, left: float, top: float, bottom: float, width: float, view: View):
    """Tick marks and frame numbers of the frames in view; a number that would cross the strip's right
    edge is drawn left of its tick, or left out where it would cover the number before it (label_x).
    Returns the last number's rectangle (x0, y0, x1, y1), None without."""
    steps = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)
    step = next((s for s in steps if width / view.span * s >= 40), steps[-1])
    last = None
    minor = max(step // 2, 1)
    first = int(view.first) // minor * minor
    for f in range(first, min(int(view.first + view.span) + 1, view.n), minor):
        x = _x(f, left, width, view)
        major = f % step == 0
        dl.add_line(imgui.ImVec2(x, bottom - (10 if major else 5)), imgui.ImVec2(x, bottom),
                    col((0.6, 0.63, 0.7, 0.7 if major else 0.35)), 1.0)
        if major:
            size = imgui.calc_text_size(str(f))
            tx = label_x(x, size.x, left + width, last[2] if last is not None else None)
            if tx is not None:
                dl.add_text(imgui.ImVec2(tx, top + 2), col((0.6, 0.63, 0.7, 0.8)), str(f))
                last = (tx, top + 2, tx + size.x, top + 2 + size.y)
    return last


def label_x(x: float, text_w: float, right: float, previous_end: float | None) -> float | None:
    """Where a tick's number starts: right of its tick at x, left of it where it would cross the strip's
    right edge; None (left out) where it would then cover the number before it, which ends at previous_end."""
    tx = x + 2 if x + 2 + text_w <= right - 2 else x - 2 - text_w
    return None if previous_end is not None and tx < previous_end + 4 else tx


def _markers(state: AppState, dl, col, left: float, top: float, width: float, view: View) -> None:
    """A lane per constraint kind: bars over the frames a constraint holds, diamonds at its frame."""
    lanes = ("drag", "pin", "path", "keyframe")
    for c in state.snap.constraints if state.snap is not None else ():
        if c.kind not in lanes:
            continue
        y = top + 7 * lanes.index(c.kind)
        rgba = theme.KIND_COLOURS[c.kind]
        rgba = rgba if c.enabled else (rgba[0], rgba[1], rgba[2], 0.3)
        if c.kind == "path":
            frames = c.get("frames")
            a, b, at = min(frames), max(frames), None
        elif c.kind == "keyframe":
            a = b = at = c.get("frame")
        else:
            (a, b), at = c.get("hold"), c.get("frame") if c.kind == "drag" else None
        if b < view.first - 1 or a > view.first + view.span + 1:
            continue
        x0, x1 = _x(a - 0.5, left, width, view), _x(b + 0.5, left, width, view)
        dl.add_rect_filled(imgui.ImVec2(x0, y), imgui.ImVec2(x1, y + 4), col(rgba), 2)
        if at is not None:
            x = _x(at, left, width, view)
            diamond = [(x, y - 3), (x + 5, y + 2), (x, y + 7), (x - 5, y + 2)]
            dl.add_convex_poly_filled([imgui.ImVec2(*p) for p in diamond], col(rgba))
