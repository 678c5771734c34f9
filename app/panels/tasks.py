"""The Tasks panel: whole-motion tasks with their inputs (generate, in-between, blend, complete,
refine), each optionally run for several seeds, with the alternatives to choose from.

A task run for several seeds is one history entry; its results are that entry's alternatives
(`Snapshot.alternatives`). Choosing one shows it in the entry's place (`Session.choose`): no new
undo step, and the others stay selectable here and under the entry in the History panel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from imgui_bundle import imgui

from app.panels.common import heading, record, tip
from app.panels.document import choose_alternative
from app.state import AppState

JOINT_GROUPS = {
    "root": ("pelvis",),
    "hands": ("left_wrist", "right_wrist"),
    "feet": ("left_foot", "right_foot", "left_ankle", "right_ankle"),
    "head": ("head",),
    "spine": ("spine1", "spine2", "spine3", "neck"),
}


@dataclass
class TaskForm:
    content: int = 0  # 0 = none, else index + 1 into the rig's content labels
    style: int = 0
    frames: int = 120
    seed: int = 0
    count: int = 1
    blend_file: str = ""
    blend_window: int = 10
    groups: dict[str, bool] = field(default_factory=lambda: {"root": True, "hands": False, "feet": True,
                                                             "head": False, "spine": False})


def form(state: AppState) -> TaskForm:
    return state.panels.setdefault("tasks", TaskForm())


def draw(state: AppState) -> None:
    session = state.session
    if session is None:
        imgui.text_disabled("loading...")
        return
    f = form(state)
    busy = state.snap is not None and state.snap.busy
    imgui.push_item_width(-90)
    _, f.seed = imgui.input_int("Seed", f.seed)
    record(state, "tasks seed")
    _, f.count = imgui.slider_int("Seeds", f.count, 1, 6)
    tip("Run the task for this many consecutive seeds: one history entry, its results to choose from")
    imgui.pop_item_width()
    generate(state, f)
    others(state, f)
    alternatives(state)
    if busy:
        imgui.text_disabled("(queued after the running job)")


def _run(state: AppState, f: TaskForm, task: str, call) -> None:
    """Queue `call(seed, count)`: the task for f.count consecutive seeds from f.seed (one entry)."""
    state.act(task, call, f.seed, f.count)


def generate(state: AppState, f: TaskForm) -> None:
    rig = state.rig
    heading("Generate")
    imgui.push_item_width(-90)
    _, f.content = imgui.combo("Content", f.content, ["(any)"] + list(rig.contents))
    _, f.style = imgui.combo("Style", f.style, ["(any)"] + list(rig.styles))
    f.frames = min(f.frames, rig.max_frames)
    _, f.frames = imgui.slider_int("Frames", f.frames, 20, rig.max_frames)
    imgui.pop_item_width()
    content = rig.contents[f.content - 1] if f.content else None
    style = rig.styles[f.style - 1] if f.style else None
    if imgui.button("Generate", (-1, 0)):
        _run(state, f, "generate", lambda seed, n: state.session.generate(seed, f.frames, content, style, n))
    tip("A new motion sampled from the prior (a new history entry)")


def others(state: AppState, f: TaskForm) -> None:
    s = state.session
    heading("From the current motion")
    if imgui.button("In-between", (-1, 0)):
        _run(state, f, "in-between", lambda seed, n: s.inbetween(seed=seed, count=n))
    tip("A new motion through the current first and last poses")
    imgui.set_next_item_width(-90)
    _, f.blend_file = imgui.input_text_with_hint("##blendfile", "motion file to blend with (.bvh / .npy)",
                                                 f.blend_file)
    record(state, "tasks blend file")
    imgui.set_next_item_width(-90)
    _, f.blend_window = imgui.slider_int("Window", f.blend_window, 2, 40)
    imgui.begin_disabled(not f.blend_file.strip())
    if imgui.button("Blend", (-1, 0)):
        path = f.blend_file.strip()
        _run(state, f, "blend", lambda seed, n: s.blend(path, f.blend_window, seed, n))
    imgui.end_disabled()
    tip("The current motion followed by the file's, with a transition of `Window` frames")
    imgui.text_disabled("keep:")
    for i, name in enumerate(JOINT_GROUPS):
        if i % 3 or i == 0:
            imgui.same_line()
        _, f.groups[name] = imgui.checkbox(name, f.groups[name])
    joints = [j for name, on in f.groups.items() if on for j in JOINT_GROUPS[name]]
    imgui.begin_disabled(not joints)
    if imgui.button("Complete", (-1, 0)):
        _run(state, f, "complete", lambda seed, n: s.complete(joints, seed, n))
    imgui.end_disabled()
    tip("Keep only the ticked joints of the current motion (every frame) and let the prior fill in the rest")
    span = state.range if s.is_take else None  # a take refines the timeline's range if one is selected
    label = "Refine" if span is None else f"Refine frames {span[0]}-{span[1]}"
    if imgui.button(f"{label}##refine", (-1, 0)):
        _run(state, f, "refine", lambda seed, n: s.refine(seed, n, frames=span))
    record(state, "tasks refine")
    tip("Clean up a noisy motion (e.g. a jittery import): the prior remakes it with planted feet, then smooth "
        "offsets put it back where the motion is, without its noise; a motion the prior cannot make comes back "
        "smoothed. A long take is refined window by window, or only the windows of the timeline's range (one "
        "undo step; Cancel keeps the windows done)")


def alternatives(state: AppState) -> None:
    """The current entry's alternatives (a task run for several seeds): pick one to show it."""
    snap = state.snap
    if snap is None or not snap.alternatives:
        return
    heading(f"Alternatives ({len(snap.alternatives)})")
    choose_alternative(state, "tasks")
