"""Keyboard shortcuts: a table of bindings and the actions they run, both plain data and functions
of the app state, so tests can run an action directly or press its keys through ImGui."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from imgui_bundle import imgui

from app.state import AppState
from app.viewport_controller import frame_character

K = imgui.Key


@dataclass(frozen=True)
class Binding:
    key: imgui.Key
    action: str
    ctrl: bool = False
    shift: bool = False
    repeat: bool = False

    @property
    def label(self) -> str:
        name = {K.space: "Space", K.left_arrow: "Left", K.right_arrow: "Right", K.escape: "Esc"}.get(
            self.key, imgui.get_key_name(self.key))
        return "+".join(["Ctrl"] * self.ctrl + ["Shift"] * self.shift + [name])


BINDINGS: tuple[Binding, ...] = (
    Binding(K.space, "play"),
    Binding(K.f, "frame"),
    Binding(K.z, "undo", ctrl=True, repeat=True),
    Binding(K.z, "redo", ctrl=True, shift=True, repeat=True),
    Binding(K.y, "redo", ctrl=True, repeat=True),
    Binding(K.left_arrow, "prev", repeat=True),
    Binding(K.right_arrow, "next", repeat=True),
    Binding(K.home, "first"),
    Binding(K.end, "last"),
    Binding(K._1, "tool drag"),
    Binding(K._2, "tool path"),
    Binding(K._3, "tool obstacle"),
    Binding(K.p, "pin"),
    Binding(K.k, "keyframe"),
    Binding(K.escape, "escape"),
    Binding(K.o, "open", ctrl=True),
    Binding(K.s, "save", ctrl=True),
)


def shortcut(action: str) -> str:
    """The key label of an action, for menus ("" when unbound)."""
    return next((b.label for b in BINDINGS if b.action == action), "")


# ---- actions ------------------------------------------------------------------------------------

def toggle_play(state: AppState) -> None:
    if state.frames > 1:
        if not state.playing and state.frame >= state.edit_frames()[1]:
            state.set_frame(state.edit_frames()[0])
        state.playing = not state.playing


def toggle_pin(state: AppState) -> None:
    """Pin the selected joint where it is at this frame (over the range if drags hold it), or unpin it."""
    if state.selected is None:
        state.messages.info("select a joint (click its handle) before pinning it")
        return
    frame, joint = state.frame, state.selected
    cons = state.snap.constraints if state.snap is not None else ()
    for c in cons:
        if c.kind == "pin" and c.get("joint") == joint and c.get("hold")[0] <= frame <= c.get("hold")[1]:
            state.act("unpin", state.session.remove_constraint, c.id)
            return
    hold = state.range if state.hold_range and state.range and state.range[0] <= frame <= state.range[1] else frame
    state.act("pin", state.session.pin, joint, hold)


def escape(state: AppState) -> None:
    if state.snap is not None and state.snap.busy:
        state.act("cancel", state.session.cancel)
    else:
        state.selected = None


def _step(state: AppState, delta: int) -> None:
    state.playing = False
    state.set_frame(state.frame + delta)


def _tool(name: str) -> Callable[[AppState], None]:
    def set_tool(state: AppState) -> None:
        state.tool = name
    return set_tool


def _request(name: str) -> Callable[[AppState], None]:
    def request(state: AppState) -> None:
        state.requests.add(name)
    return request


ACTIONS: dict[str, Callable[[AppState], None]] = {
    "play": toggle_play,
    "frame": frame_character,
    "undo": lambda s: s.act("undo", s.session.undo),
    "redo": lambda s: s.act("redo", s.session.redo),
    "prev": lambda s: _step(s, -1),
    "next": lambda s: _step(s, 1),
    "first": lambda s: _step(s, -s.frames),
    "last": lambda s: _step(s, s.frames),
    "tool drag": _tool("drag"),
    "tool path": _tool("path"),
    "tool obstacle": _tool("obstacle"),
    "pin": toggle_pin,
    "keyframe": lambda s: s.act("keyframe", s.session.set_keyframe, s.frame),
    "escape": escape,
    "open": _request("open"),
    "save": _request("save"),
}


KEY_PANELS = ("Viewport", "Timeline")  # the panels whose focus gives plain keys to the shortcuts


def pressed(plain: bool = True) -> list[str]:
    """Actions whose keys went down this frame (modifiers must match exactly); Ctrl chords only
    unless `plain`."""
    io = imgui.get_io()
    return [b.action for b in BINDINGS
            if b.ctrl == io.key_ctrl and b.shift == io.key_shift and not io.key_alt and (plain or b.ctrl)
            and imgui.is_key_pressed(b.key, b.repeat)]


def keyboard_owner(state: AppState) -> str:
    """Who gets this frame's keys: "text" while a text field is being typed into or a modal dialog is
    open (no shortcut fires), "panel" when the Viewport or Timeline has focus (every shortcut),
    "other" elsewhere (only Ctrl chords: undo, redo, open, save; none while the Console has focus)."""
    io = imgui.get_io()
    if io.want_text_input or imgui.internal.get_top_most_popup_modal() is not None:
        return "text"
    if state.focused in KEY_PANELS:
        return "panel"
    return "text" if state.focused == "Console" else "other"


def handle(state: AppState) -> None:
    """Run this frame's shortcuts for the panel that has the keyboard (see keyboard_owner)."""
    owner = keyboard_owner(state)
    if owner == "text":
        return
    for action in pressed(plain=owner == "panel"):
        ACTIONS[action](state)
