"""The editor on a long take, headless: File > Open of a take longer than the prior's window opens it
in place (file frame numbers, the file's frame rate), the timeline zooms and scrolls over it, the
take plays at its own rate, a drag edits it, Ctrl+Z undoes it, and File > Export writes the source rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from imgui_bundle import imgui

from app import events as ev
from app.demo import drag_joint
from app.panels import files
from app.panels.timeline import View
from dno.motion.take import read_take

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
K = imgui.Key


@pytest.fixture
def take_path() -> Path:
    found = sorted((MOCAP / "bandai").glob("*walk*.bvh.gz"))
    if not found:
        pytest.skip(f"no Bandai takes in {MOCAP / 'bandai'}")
    return found[0]


def test_the_timeline_view_zooms_about_the_mouse_and_scrolls_within_the_take():
    view = View().fit(6000)
    assert (view.first, view.span) == (0.0, 6000.0)
    view.zoom(3, at=3000.0)
    assert view.span == pytest.approx(6000 * 0.8 ** 3) and view.first < 3000 < view.first + view.span
    assert view.first + (3000 - view.first) == pytest.approx(3000)  # the frame under the mouse stays
    view.follow(5999)
    assert view.first + view.span == pytest.approx(6000)  # clamped at the end
    view.zoom(-50, at=0.0)
    assert (view.first, view.span) == (0.0, 6000.0)


def test_open_play_edit_undo_and_export_a_long_take_in_the_editor(studio_of, take_path, tmp_path):
    hs = studio_of()
    files.perform(hs.studio, "open", take_path)
    hs.settle()
    take = read_take(take_path)
    s = hs.state
    assert s.snap.motion.frames == take.num_frames and s.rig.fps == 30.0  # the file's frames and rate
    assert s.session.rig.max_frames < s.session._doc.frames  # longer than one window
    hs.play(ev.chord(K.space))
    start = s.playhead
    hs.frame(dt=0.5)
    assert s.playhead == pytest.approx(start + 0.5 * 30, abs=0.5)  # plays at 30 fps
    hs.play(ev.chord(K.space))
    frame = take.num_frames - 40
    s.set_frame(frame)
    hs.frame()
    before = s.snap.motion.joints.copy()
    drag_joint(hs, "right_wrist", (40, -40), steps=4)
    hs.settle()
    after = s.snap.motion.joints
    assert s.snap.labels[-1] == f"drag right_wrist @ {frame}"
    assert np.abs(after[frame] - before[frame]).max() > 0.01 and np.array_equal(after[:60], before[:60])
    hs.play(ev.chord(K.left_ctrl, K.z))
    hs.settle()
    assert np.array_equal(s.snap.motion.joints, before)
    hs.play(ev.chord(K.left_ctrl, K.left_shift, K.z))
    hs.settle()
    files.perform(hs.studio, "export_bvh", tmp_path / "out.bvh")
    hs.settle()
    s.session.wait()
    out = read_take(tmp_path / "out.bvh")
    assert out.names == take.names and out.num_frames == take.num_frames and out.frame_time == take.frame_time


def test_the_timeline_leaves_out_an_end_number_that_would_cover_the_one_before():
    from app.panels.timeline import label_x

    # 1,323 frames: the tick of 1300 lies 10 px before the strip's end, so its number goes left of the
    # tick, onto 1250's (which ends 3 px before it): it is left out, as the 1250/1300 overlap showed
    assert label_x(1000.0, 28.0, 1010.0, previous_end=975.0) is None
    assert label_x(1000.0, 28.0, 1010.0, previous_end=900.0) == 1000.0 - 2 - 28.0  # room: left of its tick
    assert label_x(500.0, 28.0, 1010.0, previous_end=450.0) == 502.0  # the usual place, right of the tick
    assert label_x(500.0, 28.0, 1010.0, previous_end=None) == 502.0


def test_the_refine_button_refines_the_windows_of_the_takes_selected_range(studio_of, take_path):
    hs = studio_of((1100, 1000))  # tall enough that the Tasks panel shows its last button
    files.perform(hs.studio, "open", take_path)
    hs.settle()
    s = hs.state
    before = s.snap.motion.joints.copy()
    s.range = (10, 20)  # as a Shift+drag on the timeline selects it
    imgui.set_current_context(hs.studio.imgui_ctx)
    imgui.set_window_focus("Tasks")
    hs.play([], then=2)
    x0, y0, x1, y1 = s.rects["tasks refine"]
    hs.play(ev.click((x0 + x1) / 2, (y0 + y1) / 2))
    hs.settle()
    hs.play([], then=2)
    doc = s.session._doc
    assert s.snap.labels[-1].startswith("refine take (1 window") and sorted(doc.windows) == [0]
    beyond = doc.grid20.to_native(doc.grid[0][1]) + 1
    assert not np.array_equal(s.snap.motion.joints[:beyond], before[:beyond])
    assert np.array_equal(s.snap.motion.joints[beyond:], before[beyond:])  # the other windows' frames: bit-exact
