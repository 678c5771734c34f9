"""Keyboard focus in the editor UI, headless: text typed into the console, a settings field or a
file dialog reaches that field and never a shortcut (app.shortcuts.keyboard_owner). Every key
arrives as a window delivers it (app.events.type_text: the key, then its character)."""

from __future__ import annotations

import pytest
from imgui_bundle import imgui

from app import events as ev
from app.headless import HeadlessStudio
from app.panels import files, tasks

K = imgui.Key
EVERY_PLAIN_KEY = "print(1, 2, 3); f k p  "  # space, 1/2/3, f, k and p are shortcuts in the viewport


@pytest.fixture
def hs(studio_of):
    return studio_of()


def document_state(hs: HeadlessStudio) -> tuple:
    """What no typing may change: history, constraints, tool, playhead, playback, camera."""
    s = hs.state
    return (s.snap.labels, s.snap.index, tuple(c.id for c in s.snap.constraints), s.tool, s.playhead, s.playing,
            s.camera, s.selected)


def click_on(hs: HeadlessStudio, name: str, at: float = 0.5) -> None:
    """Click a recorded item, `at` of the way across it (its middle by default)."""
    x0, y0, x1, y1 = hs.state.rects[name]
    hs.play(ev.click(x0 + at * (x1 - x0), (y0 + y1) / 2))


def show(hs: HeadlessStudio, panel: str) -> None:
    """Bring a panel's tab to the front (it takes the focus)."""
    imgui.set_current_context(hs.studio.imgui_ctx)
    imgui.set_window_focus(panel)
    hs.play([], then=1)


def arm(hs: HeadlessStudio) -> tuple:
    """A selected joint and a frame in the middle: a leaked P would pin, Left / Home would move."""
    hs.state.selected, hs.state.playhead = 21, 5.0
    hs.frame()
    return document_state(hs)


def test_typing_into_the_console_changes_no_document_state(hs):
    before = arm(hs)
    show(hs, "Console")
    click_on(hs, "console input")
    assert hs.state.focused == "Console"
    keys = [frame for k in (K.left_arrow, K.home, K.end) for frame in ev.chord(k)]
    hs.play(ev.type_text(f"x = 1  # {EVERY_PLAIN_KEY}") + keys + ev.type_text("\n"), then=0)
    hs.play(ev.type_text("print(22)\n"))  # right after Return: the lost "pr"
    assert hs.studio.console.wait_idle()
    texts = [line.text for line in hs.studio.console.snapshot_lines()]
    assert hs.studio.console.namespace.get("x") == 1 and "22" in texts, texts[-4:]
    hs.settle()
    assert document_state(hs) == before
    assert hs.studio.console.input == ""  # the line empties after each Return


def test_typing_into_a_settings_field_and_a_dialog_changes_no_document_state(hs):
    before = arm(hs)
    show(hs, "Tasks")
    click_on(hs, "tasks blend file")
    hs.play(ev.type_text(EVERY_PLAIN_KEY))
    assert tasks.form(hs.state).blend_file == EVERY_PLAIN_KEY
    click_on(hs, "tasks seed", at=0.1)  # the number, not its -/+ buttons
    hs.play(ev.type_text("123\n"))
    assert tasks.form(hs.state).seed == 123
    files.request(hs.state, "open")
    hs.play([], then=2)
    click_on(hs, "dialog name")
    hs.play(ev.type_text("kfp 123 .bvh"))
    assert hs.state.panels["file_dialog"].name.endswith("kfp 123 .bvh")
    hs.play(ev.chord(K.escape))  # closes the dialog, cancels nothing else
    hs.settle()
    assert "file_dialog" not in hs.state.panels and document_state(hs) == before


def test_plain_keys_act_only_in_the_viewport_or_timeline_ctrl_chords_anywhere_else(hs):
    before = arm(hs)
    for panel in ("Console", "Optimizer", "Document"):  # focused, but no text field active
        show(hs, panel)
        hs.play(ev.chord(K.space) + ev.chord(K._2) + ev.chord(K.f) + ev.chord(K.p))
        assert document_state(hs) == before, panel
    cx, cy = hs.viewport_centre()
    hs.play(ev.click(cx + 250, cy - 150))  # empty space: the viewport takes focus (and the click deselects)
    assert hs.state.focused == "Viewport"
    hs.play(ev.chord(K._2) + ev.chord(K.space))
    assert hs.state.tool == "path" and hs.state.playing


def test_after_typing_in_the_console_a_press_on_the_selected_handle_drags_it(hs):
    """The selected joint's handle sits under the gizmo's centre; ImGuizmo ignores a click while a text
    field is active, so the handle must take it (seen under Xvfb: the first drag did nothing)."""
    from app.demo import drag_joint

    arm(hs)
    hs.state.playhead = 0.0
    show(hs, "Console")
    click_on(hs, "console input")
    hs.play(ev.type_text("1\n"))
    assert imgui.get_io().want_text_input
    drag_joint(hs, "right_wrist", (40, -50), steps=6)
    hs.settle()
    assert [c.id for c in hs.state.snap.constraints] == ["drag:right_wrist@0"]
