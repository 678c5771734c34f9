"""The whole UI of one frame: the dock space and its default layout, the menu bar, every panel,
popups and messages. Each panel is a function of the app state."""

from __future__ import annotations

from imgui_bundle import imgui

from app import shortcuts
from app.panels import document, files, menus, optimizer, tasks, timeline
from app.panels.common import guarded, window

DOCK = "DNOStudioDock"
_VIEWPORT_FLAGS = imgui.WindowFlags_.no_scrollbar | imgui.WindowFlags_.no_scroll_with_mouse | imgui.WindowFlags_.no_move


def default_layout(dock_id: int, size: tuple[float, float]) -> None:
    """Viewport in the middle; document and history / console left; optimizer / tasks right; timeline below.
    History and Optimizer are brought to the front of their tab groups on the first frame."""
    internal = imgui.internal
    internal.dock_builder_remove_node(dock_id)
    internal.dock_builder_add_node(dock_id, internal.DockNodeFlagsPrivate_.dock_space)
    internal.dock_builder_set_node_size(dock_id, size)
    _, bottom, top = internal.dock_builder_split_node_py(dock_id, imgui.Dir.down, 0.2)
    _, left, rest = internal.dock_builder_split_node_py(top, imgui.Dir.left, 0.21)
    _, right, centre = internal.dock_builder_split_node_py(rest, imgui.Dir.right, 0.27)
    _, left_bottom, left_top = internal.dock_builder_split_node_py(left, imgui.Dir.down, 0.45)
    for name, node in (("Viewport", centre), ("Timeline", bottom), ("Document", left_top), ("History", left_bottom),
                       ("Console", left_bottom), ("Tasks", right), ("Optimizer", right)):
        internal.dock_builder_dock_window(name, node)
    internal.dock_builder_finish(dock_id)


def draw(studio, first: bool) -> None:
    state = studio.state
    state.focused = None
    state.rects.clear()
    guarded(state, "the menu bar", lambda: menus.main_menu(studio))
    dock_id = imgui.get_id(DOCK)
    viewport = imgui.get_main_viewport()
    if first or imgui.internal.dock_builder_get_node(dock_id) is None:
        default_layout(dock_id, (viewport.work_size.x, viewport.work_size.y))
    imgui.dock_space_over_viewport(dock_id, viewport)
    imgui.push_style_var(imgui.StyleVar_.window_padding, (2.0, 2.0))
    window(state, "Viewport", studio.viewport.draw, _VIEWPORT_FLAGS)
    imgui.pop_style_var()
    window(state, "Timeline", timeline.draw)
    window(state, "Document", document.document)
    window(state, "Console", studio.console_panel.draw)
    window(state, "History", document.history, focus=studio.frames == 1 and studio.first_layout)
    window(state, "Tasks", tasks.draw)
    window(state, "Optimizer", optimizer.draw, focus=first)
    if studio.frames == 2:  # after the tab groups got their front tabs: the keys go to the viewport
        imgui.set_window_focus("Viewport")
    guarded(state, "the file dialog", lambda: files.draw(studio))
    guarded(state, "the recovery offer", lambda: menus.recovery(studio))
    guarded(state, "the shortcuts help", lambda: menus.help_window(state))
    guarded(state, "the messages", lambda: menus.messages(state))
    guarded(state, "a shortcut", lambda: shortcuts.handle(state))
    guarded(state, "a menu request", lambda: menus.requests(studio))
    studio.step_jobs()
