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
        state.messages.error(f"{what} failed: {type(e).__name__}: {e}")


def window(state: AppState, name: str, body: Callable[[AppState], None], flags: int = 0, focus: bool = False) -> None:
    """An ImGui window whose body is a function of the state (focus: bring its tab to the front)."""
    def run() -> None:
        if focus:
            imgui.set_next_window_focus()
        visible, _ = imgui.begin(name, None, flags)
        if visible:
            body(state)
        imgui.end()

    guarded(state, f"the {name.split('#')[0]} panel", run)


def tip(text: str) -> None:
    """A tooltip for the previous item (also when it is disabled)."""
    if imgui.is_item_hovered(imgui.HoveredFlags_.allow_when_disabled):
        imgui.set_tooltip(text)


def heading(text: str) -> None:
    imgui.spacing()
    imgui.text_disabled(text.upper())
    imgui.separator()
