"""Panels about the document: the selected joint, the constraints list, the undo history."""

from __future__ import annotations

from imgui_bundle import imgui

from app import theme
from app.panels.common import heading, record, tip
from app.shortcuts import shortcut, toggle_pin
from app.state import AppState


def constraint_frame(c) -> int | None:
    """The frame to jump to for a constraint (None for obstacles, which have no frame)."""
    if c.kind in ("drag", "keyframe"):
        return int(c.get("frame"))
    if c.kind == "pin":
        return int(c.get("hold")[0])
    if c.kind == "path":
        return int(min(c.get("frames")))
    return None


def selection(state: AppState) -> None:
    heading("Selection")
    names = ["(none)"] + (list(state.rig.joint_names) if state.rig is not None else [])
    current = 0 if state.selected is None else state.selected + 1
    imgui.set_next_item_width(-1)
    changed, current = imgui.combo("##joint", current, names)
    if changed:
        state.selected = None if current == 0 else current - 1
    pose = state.pose
    if state.selected is not None and pose is not None:
        x, y, z = pose[state.selected]
        imgui.text_disabled(f"at frame {state.frame}: ({x:+.2f}, {y:+.2f}, {z:+.2f}) m")
    imgui.begin_disabled(state.selected is None or state.session is None)
    if imgui.button("Pin / unpin"):
        toggle_pin(state)
    tip(f"Hold the selected joint where it is at this frame during later edits [{shortcut('pin')}]")
    imgui.end_disabled()
    imgui.same_line()
    imgui.begin_disabled(state.session is None or state.frames == 0)
    if imgui.button("Keyframe pose"):
        state.act("keyframe", state.session.set_keyframe, state.frame)
    tip(f"Lock the whole pose at this frame [{shortcut('keyframe')}]")
    imgui.end_disabled()


def constraints(state: AppState) -> None:
    heading("Constraints")
    cons = state.snap.constraints if state.snap is not None else ()
    if not cons:
        imgui.text_disabled("None yet: drag a joint, draw a path\nor place an obstacle.")
        return
    flags = imgui.TableFlags_.row_bg | imgui.TableFlags_.borders_inner_h | imgui.TableFlags_.sizing_stretch_prop
    if not imgui.begin_table("##constraints", 5, flags):
        return
    imgui.table_setup_column("on", imgui.TableColumnFlags_.width_fixed)
    imgui.table_setup_column("what", imgui.TableColumnFlags_.width_stretch)
    imgui.table_setup_column("weight", imgui.TableColumnFlags_.width_fixed)
    imgui.table_setup_column("go", imgui.TableColumnFlags_.width_fixed)
    imgui.table_setup_column("del", imgui.TableColumnFlags_.width_fixed)
    for i, c in enumerate(cons):
        imgui.push_id(i)
        _constraint_row(state, c)
        imgui.pop_id()
    imgui.end_table()


def _constraint_row(state: AppState, c) -> None:
    imgui.table_next_row()
    imgui.table_next_column()
    changed, on = imgui.checkbox("##on", c.enabled)
    if changed:
        state.act("toggle constraint", state.session.toggle_constraint, c.id, on)
    tip("Enable / disable (enabling optimises for it)")
    imgui.table_next_column()
    rgba = theme.KIND_COLOURS.get(c.kind, theme.MUTED)
    imgui.push_text_wrap_pos(0.0)  # wrap at the column's edge: a narrow panel shows the whole label
    imgui.text_colored(imgui.ImVec4(*rgba) if c.enabled else imgui.ImVec4(*theme.MUTED), c.label)
    imgui.pop_text_wrap_pos()
    record(state, f"constraint {c.id}")
    tip(c.id)
    imgui.table_next_column()
    imgui.set_next_item_width(52 * imgui.get_font_size() / 13)
    typed = state.panels.setdefault("constraint weights", {})  # weights being typed, by constraint id
    changed, weight = imgui.input_float("##weight", typed.get(c.id, c.weight), 0.0, 0.0, "%.2g")
    if changed:
        typed[c.id] = weight  # shown while typing; applied when the field is left
    if imgui.is_item_deactivated_after_edit():
        weight = typed.pop(c.id, c.weight)
        if weight != c.weight:
            state.act("set weight", state.session.set_weight, c.id, weight)
    tip("Weight against the other constraints and content preservation (applied on Enter)")
    imgui.table_next_column()
    frame = constraint_frame(c)
    imgui.begin_disabled(frame is None)
    if imgui.small_button("go"):
        state.playing = False
        state.set_frame(frame)
    imgui.end_disabled()
    tip("Jump to its frame")
    imgui.table_next_column()
    if imgui.small_button("x"):
        state.act("remove constraint", state.session.remove_constraint, c.id)
    tip("Delete")


def history(state: AppState) -> None:
    """The undo history; clicking an entry undoes or redoes to it."""
    snap = state.snap
    imgui.begin_disabled(snap is None or not snap.can_undo)
    if imgui.button("Undo"):
        state.act("undo", state.session.undo)
    tip(shortcut("undo"))
    imgui.end_disabled()
    imgui.same_line()
    imgui.begin_disabled(snap is None or not snap.can_redo)
    if imgui.button("Redo"):
        state.act("redo", state.session.redo)
    tip(shortcut("redo"))
    imgui.end_disabled()
    if snap is None:
        return
    imgui.begin_child("##history", (0, 0))
    for i, label in enumerate(snap.labels):
        current = i == snap.index
        clicked, _ = imgui.selectable(f"{i + 1:3d}  {label}##h{i}", current)
        tip(label)  # the whole label, when the panel is narrower than it
        if clicked and not current:
            go_to(state, i)
        if current and imgui.is_window_appearing():
            imgui.set_scroll_here_y()
        if current and snap.alternatives:  # a task run for several seeds: its results, to pick from
            imgui.indent()
            choose_alternative(state, "history")
            imgui.unindent()
    imgui.end_child()


def choose_alternative(state: AppState, where: str) -> None:
    """Radio buttons, one per alternative of the current entry; a click shows that one (no undo step)."""
    snap = state.snap
    for k, label in enumerate(snap.alternatives):
        if imgui.radio_button(f"{label}##{where}{k}", snap.chosen == k) and snap.chosen != k:
            state.act("choose", state.session.choose, k)
        record(state, f"{where} alternative {k}")


def go_to(state: AppState, index: int) -> None:
    """Undo or redo until history entry `index` is the current one."""
    snap = state.snap
    steps = index - snap.index
    method = state.session.redo if steps > 0 else state.session.undo
    for _ in range(abs(steps)):
        state.act("history", method)


def document(state: AppState) -> None:
    """The left panel: selection and constraints."""
    selection(state)
    constraints(state)
