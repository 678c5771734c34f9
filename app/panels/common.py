"""Small helpers every panel uses: a window that survives its body raising, tooltips."""

from __future__ import annotations

import logging
from collections.abc import Callable

from imgui_bundle import imgui

from app.state import AppState

log = logging.getLogger(__name__)


def guarded(state: AppState, what: str, body: Callable[[], None]) -> None:
    """Run an ImGui-building body; if it raises, unwind ImGui's stacks and show a message instead."""
    saved = imgui.internal.ErrorRecoveryState()
    imgui.internal.error_recovery_store_state(saved)
    try:
        body()
    except Exception as e:  # noqa: BLE001 — a bug in one panel must not take the editor down
        log.exception("%s failed", what)
        imgui.internal.error_recovery_try_to_recover_state(saved)
        state.messages.error(f"{what} hit a bug in the editor ({type(e).__name__}) and was skipped; "
                             "the log has the details")


def window(state: AppState, name: str, body: Callable[[AppState], None], flags: int = 0, focus: bool = False) -> None:
    """An ImGui window whose body is a function of the state (focus: bring its tab to the front)."""
    def run() -> None:
        if focus:
            imgui.set_next_window_focus()
        visible, _ = imgui.begin(name, None, flags)
        record_window(state, f"panel {name}")
        if imgui.is_window_focused(imgui.FocusedFlags_.root_and_child_windows):
            state.focused = name  # the shortcuts ask (app.shortcuts.keyboard_owner)
        if visible:
            body(state)
        imgui.end()

    guarded(state, f"the {name.split('#')[0]} panel", run)


Rect = tuple[float, float, float, float]  # (x0, y0, x1, y1) in window coordinates (logical px)


def record(state: AppState, name: str) -> Rect:
    """Remember where the last item was drawn this frame under `name` (the layout test checks that
    everything fits; tests click on what they find there). Returns its rectangle."""
    lo, hi = imgui.get_item_rect_min(), imgui.get_item_rect_max()
    state.rects[name] = (lo.x, lo.y, hi.x, hi.y)
    return state.rects[name]


def record_window(state: AppState, name: str) -> None:
    """Remember the current window's rectangle under `name`."""
    pos, size = imgui.get_window_pos(), imgui.get_window_size()
    state.rects[name] = (pos.x, pos.y, pos.x + size.x, pos.y + size.y)


def label_width(label: str) -> float:
    """The width of a label's visible text (what precedes "##")."""
    return imgui.calc_text_size(label, None, True).x


def button_width(label: str) -> float:
    return label_width(label) + 2 * imgui.get_style().frame_padding.x


def checkbox_width(label: str) -> float:
    return imgui.get_frame_height() + imgui.get_style().item_inner_spacing.x + label_width(label)


class Row:
    """Items side by side while they fit the window's width; an item that would not fit starts the
    next line (a toolbar wraps instead of losing its last buttons off the edge)."""

    def __init__(self) -> None:
        self.first = True

    def next(self, width: float, spacing: float = -1.0) -> None:
        """Call before an item `width` logical pixels wide."""
        if not self.first:
            imgui.same_line(0.0, spacing)
            if imgui.get_content_region_avail().x < width:
                imgui.new_line()
        self.first = False


TIP_WIDTH_EM = 36  # a tooltip wraps at this many font heights: a long one stays on a 1280-pixel screen


def tip(text: str) -> None:
    """A tooltip for the previous item (also when it is disabled), wrapped at TIP_WIDTH_EM."""
    if imgui.is_item_hovered(imgui.HoveredFlags_.allow_when_disabled):
        imgui.begin_tooltip()
        imgui.push_text_wrap_pos(imgui.get_font_size() * TIP_WIDTH_EM)
        imgui.text_unformatted(text)
        imgui.pop_text_wrap_pos()
        imgui.end_tooltip()


def heading(text: str) -> None:
    imgui.spacing()
    imgui.text_disabled(text.upper())
    imgui.separator()


def steps_text(n: int) -> str:
    """'1 step', '0 steps', '12 steps': a run's step count as the status lines say it."""
    return f"{n} step" if n == 1 else f"{n} steps"
