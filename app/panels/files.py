"""File operations: a small in-app file browser (no native dialog needed, so it works under Xvfb
and over SSH), and what each File menu command does with the path it gets."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from imgui_bundle import imgui

from app.exports import VideoExport, export_png
from app.panels.common import record
from app.state import AppState

MOTION_EXTS = (".bvh", ".bvh.gz", ".npy")
MODES: dict[str, tuple[str, tuple[str, ...], bool]] = {  # title, extensions, saving?
    "open": ("Open motion or project", MOTION_EXTS + (".dno",), False),
    "save": ("Save project", (".dno",), True),
    "export_bvh": ("Export BVH", (".bvh",), True),
    "export_npy": ("Export joints .npy", (".npy",), True),
    "export_png": ("Export PNG", (".png",), True),
    "export_mp4": ("Export MP4", (".mp4",), True),
}


@dataclass
class FileDialog:
    mode: str
    directory: Path = field(default_factory=Path.home)
    name: str = ""
    opened: bool = False


def request(state: AppState, mode: str) -> None:
    """Open the file browser for a File menu command."""
    project = state.session.project if state.session is not None else None
    if state.prefs.get("folder") or not project:
        directory = state.prefs.folder()  # the last folder a dialog used (home if none, or if it is gone)
    else:
        directory = Path(project).parent
    name = ""
    if MODES[mode][2]:
        stem = Path(project).stem if project else "motion"
        name = stem + MODES[mode][1][0]
    state.panels["file_dialog"] = FileDialog(mode, directory, name)


def _matches(name: str, exts: tuple[str, ...]) -> bool:
    return name.lower().endswith(exts)


def _listing(d: Path, exts: tuple[str, ...]) -> tuple[list[str], list[str]]:
    try:
        entries = sorted(os.scandir(d), key=lambda e: e.name.lower())
    except OSError:
        return [], []
    dirs = [e.name for e in entries if e.is_dir() and not e.name.startswith(".")]
    files = [e.name for e in entries if e.is_file() and _matches(e.name, exts)]
    return dirs, files


def draw(studio) -> None:
    """The browser as a modal popup while a FileDialog is pending."""
    state = studio.state
    dlg: FileDialog | None = state.panels.get("file_dialog")
    if dlg is None:
        return
    title, exts, saving = MODES[dlg.mode]
    if not dlg.opened:
        imgui.open_popup(title)
        dlg.opened = True
    imgui.set_next_window_size((620, 440), imgui.Cond_.appearing)
    visible, _ = imgui.begin_popup_modal(title, None)
    if not visible:
        state.panels.pop("file_dialog", None)
        return
    imgui.text_disabled(str(dlg.directory))
    if imgui.small_button("Up"):
        dlg.directory = dlg.directory.parent
    dirs, files = _listing(dlg.directory, exts)
    imgui.begin_child("##files", (0, -2.2 * imgui.get_frame_height_with_spacing()), imgui.ChildFlags_.borders)
    for d in dirs:
        if imgui.selectable(f"[{d}]", False)[0]:
            dlg.directory = dlg.directory / d
    for f in files:
        clicked, _ = imgui.selectable(f, f == dlg.name, imgui.SelectableFlags_.allow_double_click)
        if clicked:
            dlg.name = f
            if imgui.is_mouse_double_clicked(0):
                _finish(studio, dlg)
    imgui.end_child()
    imgui.set_next_item_width(-1)
    entered, dlg.name = imgui.input_text("##name", dlg.name, imgui.InputTextFlags_.enter_returns_true)
    record(state, "dialog name")
    ok = imgui.button("Save" if saving else "Open", (120, 0)) or entered
    imgui.same_line()
    if imgui.button("Cancel", (120, 0)) or imgui.is_key_pressed(imgui.Key.escape):
        state.panels.pop("file_dialog", None)
        imgui.close_current_popup()
    elif ok and dlg.name.strip():
        _finish(studio, dlg)
    imgui.end_popup()


def _finish(studio, dlg: FileDialog) -> None:
    path = Path(dlg.name.strip()).expanduser()
    path = path if path.is_absolute() else dlg.directory / path
    studio.state.panels.pop("file_dialog", None)
    imgui.close_current_popup()
    perform(studio, dlg.mode, path)


def perform(studio, mode: str, path: Path) -> None:
    """Run a File command on `path` (also called by tests and the recent-files menu)."""
    state = studio.state
    s = state.session
    exts, saving = MODES[mode][1], MODES[mode][2]
    if saving and not _matches(path.name, exts):
        path = path.with_name(path.name + exts[0])
    if mode == "open":
        if not path.exists():
            state.messages.error(f"Could not open {path}: there is no such file")
            return
        if path.suffix.lower() == ".dno":
            state.act("open project", s.open_project, path)
        else:
            state.act("import", s.import_motion, path)
        state.set_frame(0)
        state.ghost, state.selected = None, None
    elif mode == "save":
        state.act("save", s.save, path)
    elif mode == "export_bvh":
        state.act("export BVH", s.export_bvh, path)
    elif mode == "export_npy":
        state.act("export .npy", s.export_npy, path)
    elif mode == "export_png":
        state.act("export PNG", export_png, studio.renderer, state, path)
    elif mode == "export_mp4":
        state.act("export MP4", studio.start_video, path)
    if not state.failed:
        studio.recent.add(path)
        state.prefs.set("folder", str(path.resolve().parent))  # the next dialog starts here
        if mode != "open":
            state.messages.info(f"{MODES[mode][0]}: wrote {path}")


def video(state: AppState, job: VideoExport | None) -> None:
    """The progress of a running MP4 export (in the status area)."""
    if job is not None:
        imgui.progress_bar(job.progress, (200, 0), f"MP4 {job.done}/{len(job.frames)}")
