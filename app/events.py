"""Input events: what the window produces and what tests synthesise, fed to ImGui the same way.

The glfw window translates its callbacks into these records (`from_glfw_key` maps key codes);
tests build them directly. `feed` hands a batch to ImGui's input queue; everything downstream
(panels, the viewport controller, shortcuts) reads ImGui's state, so a synthetic event takes the
exact path a real one does.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from imgui_bundle import imgui

LEFT, RIGHT, MIDDLE = 0, 1, 2  # ImGui's mouse button numbering (glfw's too)


@dataclass(frozen=True)
class MouseMove:
    """The cursor at (x, y) in window coordinates (logical pixels, top-left origin)."""

    x: float
    y: float


@dataclass(frozen=True)
class MouseButton:
    button: int
    down: bool


@dataclass(frozen=True)
class Scroll:
    dx: float
    dy: float


@dataclass(frozen=True)
class Key:
    """A key going down or up; `key` is an imgui.Key (modifier keys included)."""

    key: imgui.Key
    down: bool


@dataclass(frozen=True)
class Text:
    """Typed characters (for text fields)."""

    text: str


@dataclass(frozen=True)
class Focus:
    focused: bool


Event = MouseMove | MouseButton | Scroll | Key | Text | Focus

_MODIFIERS = {
    imgui.Key.left_ctrl: imgui.Key.mod_ctrl, imgui.Key.right_ctrl: imgui.Key.mod_ctrl,
    imgui.Key.left_shift: imgui.Key.mod_shift, imgui.Key.right_shift: imgui.Key.mod_shift,
    imgui.Key.left_alt: imgui.Key.mod_alt, imgui.Key.right_alt: imgui.Key.mod_alt,
    imgui.Key.left_super: imgui.Key.mod_super, imgui.Key.right_super: imgui.Key.mod_super,
}


def feed(events: Iterable[Event], io: imgui.IO | None = None) -> None:
    """Queue events on ImGui's input queue (before imgui.new_frame()).

    A modifier key also sets ImGui's modifier state (ImGuiMod_*), as a platform backend does.
    """
    io = io or imgui.get_io()
    for e in events:
        if isinstance(e, MouseMove):
            io.add_mouse_pos_event(float(e.x), float(e.y))
        elif isinstance(e, MouseButton):
            io.add_mouse_button_event(int(e.button), bool(e.down))
        elif isinstance(e, Scroll):
            io.add_mouse_wheel_event(float(e.dx), float(e.dy))
        elif isinstance(e, Key):
            if e.key in _MODIFIERS:
                io.add_key_event(_MODIFIERS[e.key], e.down)
            io.add_key_event(e.key, e.down)
        elif isinstance(e, Text):
            io.add_input_characters_utf8(e.text)
        elif isinstance(e, Focus):
            io.add_focus_event(e.focused)


# ---- glfw key codes -> imgui keys ----------------------------------------------------------------
# glfw3.h's key codes are stable, so they are written out: glfw must not load before a display is known.

_GLFW_SPECIAL = {
    32: "space", 39: "apostrophe", 44: "comma", 45: "minus", 46: "period", 47: "slash", 59: "semicolon",
    61: "equal", 91: "left_bracket", 92: "backslash", 93: "right_bracket", 96: "grave_accent",
    256: "escape", 257: "enter", 258: "tab", 259: "backspace", 260: "insert", 261: "delete",
    262: "right_arrow", 263: "left_arrow", 264: "down_arrow", 265: "up_arrow", 266: "page_up",
    267: "page_down", 268: "home", 269: "end", 335: "keypad_enter",
    340: "left_shift", 341: "left_ctrl", 342: "left_alt", 343: "left_super",
    344: "right_shift", 345: "right_ctrl", 346: "right_alt", 347: "right_super",
}


def from_glfw_key(code: int) -> imgui.Key | None:
    """The imgui.Key of a glfw key code (None for keys the editor does not use)."""
    if 65 <= code <= 90:  # A..Z
        return getattr(imgui.Key, chr(code).lower())
    if 48 <= code <= 57:  # 0..9
        return getattr(imgui.Key, f"_{code - 48}")
    if 290 <= code <= 301:  # F1..F12
        return getattr(imgui.Key, f"f{code - 289}")
    name = _GLFW_SPECIAL.get(code)
    return getattr(imgui.Key, name) if name else None


# ---- helpers for tests and scripted demos ---------------------------------------------------------

def click(x: float, y: float, button: int = LEFT) -> list[list[Event]]:
    """Frames of events for a click at (x, y): move, press, release (one frame each)."""
    return [[MouseMove(x, y)], [MouseButton(button, True)], [MouseButton(button, False)]]


def drag(start: tuple[float, float], end: tuple[float, float], steps: int = 6, button: int = LEFT,
         release: bool = True) -> list[list[Event]]:
    """Frames of events for a press at `start`, `steps` moves to `end` and a release."""
    (x0, y0), (x1, y1) = start, end
    frames: list[list[Event]] = [[MouseMove(x0, y0)], [MouseButton(button, True)]]
    for i in range(1, steps + 1):
        t = i / steps
        frames.append([MouseMove(x0 + t * (x1 - x0), y0 + t * (y1 - y0))])
    if release:
        frames.append([MouseButton(button, False)])
    return frames


_SHIFTED = dict(zip('!@#$%^&*()_+:"<>?{}|~', "1234567890-=;',./[]\\`", strict=True))  # a US keyboard's Shift row
_PUNCTUATION = {" ": "space", "'": "apostrophe", ",": "comma", "-": "minus", ".": "period", "/": "slash",
                ";": "semicolon", "=": "equal", "[": "left_bracket", "\\": "backslash", "]": "right_bracket",
                "`": "grave_accent"}


def key_of(char: str) -> tuple[imgui.Key, bool]:
    """The key a US keyboard types `char` with, and whether Shift is held for it."""
    shift = char.isupper() or char in _SHIFTED
    base = _SHIFTED.get(char, char.lower())
    if base.isalpha():
        return getattr(imgui.Key, base), shift
    if base.isdigit():
        return getattr(imgui.Key, f"_{base}"), shift
    return getattr(imgui.Key, _PUNCTUATION[base]), shift


def type_text(text: str) -> list[list[Event]]:
    """Frames of typing `text` as a window delivers it: per character its key goes down together with
    the character (glfw's key callback, then its char callback), then the key goes up; Shift around
    capitals and shifted symbols. "\\n" presses Enter."""
    frames: list[list[Event]] = []
    for char in text:
        if char == "\n":
            frames += [[Key(imgui.Key.enter, True)], [Key(imgui.Key.enter, False)]]
            continue
        key, shift = key_of(char)
        down = [Key(imgui.Key.left_shift, True)] if shift else []
        up = [Key(imgui.Key.left_shift, False)] if shift else []
        frames += [down + [Key(key, True), Text(char)], [Key(key, False)] + up]
    return frames


def chord(*keys: imgui.Key) -> list[list[Event]]:
    """Frames pressing `keys` in order (modifiers first), then releasing them in reverse."""
    return [[Key(k, True) for k in keys], [Key(k, False) for k in reversed(keys)]]
