"""The menu bar (File, Edit, View, Tools, Help), the autosave recovery offer, the shortcuts help
and the dismissable messages."""

from __future__ import annotations

from pathlib import Path

from imgui_bundle import imgui

from app import theme
from app.panels import document, files
from app.panels.common import record, record_window
from app.shortcuts import BINDINGS, shortcut
from app.state import AppState
from app.viewport_controller import frame_character


def main_menu(studio) -> None:
    if not imgui.begin_main_menu_bar():
        return
    state = studio.state
    ready = state.session is not None
    if imgui.begin_menu("File"):
        file_menu(studio, ready)
        imgui.end_menu()
    if imgui.begin_menu("Edit", ready):
        edit_menu(state)
        imgui.end_menu()
    if imgui.begin_menu("View"):
        view_menu(state)
        imgui.end_menu()
    if imgui.begin_menu("Tools"):
        for name in ("drag", "path", "obstacle"):
            if imgui.menu_item(name.capitalize(), shortcut(f"tool {name}"), state.tool == name)[0]:
                state.tool = name
        imgui.end_menu()
    if imgui.begin_menu("Help"):
        if imgui.menu_item("Shortcuts", "", state.panels.get("help", False))[0]:
            state.panels["help"] = not state.panels.get("help", False)
        imgui.end_menu()
    status(studio)
    imgui.end_main_menu_bar()


def file_menu(studio, ready: bool) -> None:
    state = studio.state
    if imgui.menu_item("Open...", shortcut("open"), False, ready)[0]:
        files.request(state, "open")
    if imgui.begin_menu("Open Recent", ready and bool(studio.recent.items)):
        for p in studio.recent.items:
            if imgui.menu_item_simple(p):
                files.perform(studio, "open", Path(p))
        imgui.end_menu()
    imgui.separator()
    if imgui.menu_item("Save Project", shortcut("save"), False, ready)[0]:
        state.requests.add("save")
    if imgui.menu_item("Save Project As...", "", False, ready)[0]:
        files.request(state, "save")
    imgui.separator()
    for mode in ("export_bvh", "export_npy", "export_png", "export_mp4"):
        if imgui.menu_item(files.MODES[mode][0] + "...", "", False, ready)[0]:
            files.request(state, mode)
    imgui.separator()
    recoverable = studio.state.host.recoverable
    if imgui.begin_menu("Recover Autosave", ready and bool(recoverable)):
        from editing.autosave import describe  # ready: the session, so editing, is loaded

        for r in recoverable:
            if imgui.menu_item_simple(describe(r)):
                state.act("recover", state.host.recover, r.path)
        imgui.end_menu()
    imgui.separator()
    if imgui.menu_item("Quit", "", False, True)[0]:
        state.quit = True


def edit_menu(state: AppState) -> None:
    snap = state.snap
    if imgui.menu_item("Undo", shortcut("undo"), False, snap is not None and snap.can_undo)[0]:
        state.act("undo", state.session.undo)
    if imgui.menu_item("Redo", shortcut("redo"), False, snap is not None and snap.can_redo)[0]:
        state.act("redo", state.session.redo)
    if imgui.begin_menu("History", snap is not None and bool(snap.labels)):
        for i, label in enumerate(snap.labels):
            if imgui.menu_item(f"{i + 1}. {label}", "", i == snap.index)[0] and i != snap.index:
                document.go_to(state, i)
        imgui.end_menu()
    imgui.separator()
    busy = snap is not None and snap.busy
    if imgui.menu_item("Cancel optimisation", "Esc", False, busy)[0]:
        state.act("cancel", state.session.cancel)
    if imgui.menu_item("Clear selection", "", False, state.selected is not None)[0]:
        state.selected = None


def view_menu(state: AppState) -> None:
    v = state.view
    v.ghost = imgui.menu_item("Ghost of the pre-edit motion", "", v.ghost)[1]
    v.onion = imgui.menu_item("Onion skins", "", v.onion)[1]
    v.motion_paths = imgui.menu_item("Motion paths", "", v.motion_paths)[1]
    v.trajectory = imgui.menu_item("Root trajectory", "", v.trajectory)[1]
    v.handles = imgui.menu_item("Joint handles", "", v.handles)[1]
    v.gizmo = imgui.menu_item("Translate gizmo on the selection", "", v.gizmo)[1]
    v.follow = imgui.menu_item("Follow the character", "", v.follow)[1]
    imgui.separator()
    if imgui.menu_item("Frame the character", shortcut("frame"), False)[0]:
        frame_character(state)


def status(studio) -> None:
    """Right side of the menu bar: the job, video export progress, frame time."""
    state = studio.state
    snap = state.snap
    text = state.host.status if state.session is None else ("optimising" if snap is not None and snap.busy else "ready")
    if studio.video is not None:
        files.video(state, studio.video)
    label = f"{text}   {studio.shown_ms:5.1f} ms"
    imgui.set_cursor_pos_x(imgui.get_window_width() - imgui.calc_text_size(label).x - 16)
    imgui.text_disabled(label)


def requests(studio) -> None:
    """Requests queued by shortcuts: open / save."""
    state = studio.state
    if "open" in state.requests and state.session is not None:
        files.request(state, "open")
    if "save" in state.requests and state.session is not None:
        if state.session.project is not None:
            files.perform(studio, "save", Path(state.session.project))
        else:
            files.request(state, "save")
    state.requests.clear()


def recovery(studio) -> None:
    """Offer, once, to recover autosaves of sessions that did not close cleanly."""
    state = studio.state
    host = state.host
    if not host.recoverable or state.session is None or state.panels.get("recovery_done"):
        return
    from editing.autosave import describe  # the session exists: editing is loaded

    title = "Recover unsaved work?"
    if not state.panels.get("recovery_open"):
        imgui.open_popup(title)
        state.panels["recovery_open"] = True
    if not imgui.begin_popup_modal(title, None, imgui.WindowFlags_.always_auto_resize)[0]:
        return
    imgui.text("These editing sessions did not close cleanly:")
    for r in list(host.recoverable):
        imgui.bullet_text(describe(r))
        imgui.same_line()
        if imgui.small_button(f"Recover##{r.path}"):
            state.act("recover", host.recover, r.path)
            state.panels["recovery_done"] = True
            imgui.close_current_popup()
        imgui.same_line()
        clicked = imgui.small_button(f"Discard##{r.path}")
        record(state, f"recovery discard {r.path.name}")
        if clicked:
            state.act("discard autosave", host.discard, r.path)
    if not host.recoverable:  # every one discarded
        state.panels["recovery_done"] = True
        imgui.close_current_popup()
    if imgui.button("Not now"):
        state.panels["recovery_done"] = True
        imgui.close_current_popup()
    imgui.same_line()
    clicked = imgui.button("Discard all")
    record(state, "recovery discard all")
    if clicked:
        for r in list(host.recoverable):
            state.act("discard autosave", host.discard, r.path)
        state.panels["recovery_done"] = True
        imgui.close_current_popup()
    imgui.end_popup()


def help_window(state: AppState) -> None:
    if not state.panels.get("help"):
        return
    imgui.set_next_window_size((380, 0), imgui.Cond_.appearing)
    visible, open_ = imgui.begin("Shortcuts", True)
    if visible:
        for b in BINDINGS:
            imgui.text(f"{b.label:18s}")
            imgui.same_line(150)
            imgui.text_disabled(b.action)
        imgui.separator()
        imgui.text_wrapped("Viewport: left-drag a handle to move the joint; left-drag empty space or Alt+left "
                           "orbits; middle or Shift+left pans; right-drag orbits in any tool; wheel zooms.")
    imgui.end()
    state.panels["help"] = bool(open_)


def messages(state: AppState) -> None:
    """Messages stacked at the top right of the 3D view (clear of the run status in the Optimizer panel
    and at the view's bottom); each goes away by itself, or with its x. The mouse on them holds them."""
    items = state.messages.items
    state.panels["messages hovered"] = False
    if not items:
        return
    view = state.rects.get("viewport image")
    if view is None:
        vp = imgui.get_main_viewport()
        view = (vp.work_pos.x, vp.work_pos.y, vp.work_pos.x + vp.work_size.x, vp.work_pos.y + vp.work_size.y)
    width = max(min(440.0, view[2] - view[0] - 20), 200.0)
    imgui.set_next_window_pos((view[2] - 10, view[1] + 8), imgui.Cond_.always, (1.0, 0.0))
    imgui.set_next_window_size_constraints((width, 0), (width, max((view[3] - view[1]) * 0.6, 80)))
    flags = (imgui.WindowFlags_.no_decoration | imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_docking
             | imgui.WindowFlags_.no_focus_on_appearing | imgui.WindowFlags_.no_nav)
    imgui.set_next_window_bg_alpha(0.94)
    if imgui.begin("##messages", None, flags)[0]:
        for i, m in enumerate(list(items)):
            imgui.push_id(i)
            colour = theme.BAD if m.level == "error" else theme.GOOD
            imgui.text_colored(imgui.ImVec4(*colour), "Error" if m.level == "error" else "Info")
            imgui.same_line()
            imgui.set_cursor_pos_x(max(imgui.get_cursor_pos_x(), imgui.get_window_width() - 34))
            if imgui.small_button("x"):
                state.messages.dismiss(i)
            record(state, f"message {i} close")
            imgui.push_text_wrap_pos(width - 12)
            imgui.text_unformatted(m.text)
            imgui.pop_text_wrap_pos()
            imgui.separator()
            imgui.pop_id()
        record_window(state, "messages")
        state.panels["messages hovered"] = imgui.is_window_hovered()
    imgui.end()
