"""A take's drags at native frames between the prior's 20 fps frames (editing.take_frames): met at the frame
the user dragged, in the session and in the file exported onto the source rig, and shown, saved and undone
at that native frame."""

from __future__ import annotations

import numpy as np
import pytest

from dno.motion.retarget import resample
from dno.motion.take import read_take, take_joints
from dno.optim.windows import Placement
from editing import EditConfig, Session, Settings
from editing import constraints as cons
from editing.take_frames import NativeGrid
from editing.take_window import native_rows

WRIST = 21
MET_M = 0.003  # the session's miss at the dragged native frame (float32 joints, µm-rounded targets)
EXPORTED_M = 0.01  # the exported file's: the re-aim onto the rig's bone lengths adds a few mm


def _curvy_grid(ratio: float, frames: int = 61) -> NativeGrid:
    """A grid on a native motion (frames, 22, 3) that curves between 20 fps frames (a circle per 12 frames)."""
    t = np.arange(frames)[:, None] * np.linspace(0.5, 1.5, 22)[None]
    native = np.stack([np.cos(t), np.sin(t) + 1.0, 0.1 * t], -1).astype(np.float32)
    return NativeGrid(native, resample(native, 20.0 * ratio, 20.0).astype(np.float32), ratio)


@pytest.mark.parametrize("ratio", [6.0, 1.5, 1.25])
def test_a_drag_held_on_the_grid_frames_around_it_passes_through_its_target(ratio):
    grid = _curvy_grid(ratio)
    place = Placement(0.7, np.array([0.3, 0.0, -0.2]))
    for frame in (13, 14, 31):
        to = (0.2, 1.4, 0.5)
        local = grid.to_window(cons.drag(WRIST, frame, to), 2, place)
        lo, hi = local.get("hold")
        assert lo <= local.get("frame") <= hi and hi - lo == (0 if (frame / ratio).is_integer() else 1)
        edited = np.array(grid.source, np.float64)
        edited[lo + 2:hi + 3, WRIST] = place.to_world(np.asarray(local.get("to")))  # what the window's drag holds
        shown = native_rows(grid.native_source, grid.source, ratio, edited, np.array([frame]))[0]
        assert np.linalg.norm(shown[WRIST] - to) < 1e-5  # held on the nearest grid frame alone it misses
        back = grid.to_take(local, 2, place)
        assert back.id == cons.drag_id(WRIST, frame) and back.get("frame") == frame
        assert back.get("hold") == (frame, frame) and np.allclose(back.get("to"), to, atol=2e-6)


def test_a_pin_between_grid_frames_covers_them_and_comes_back_at_its_native_frames():
    grid = _curvy_grid(1.5)
    place = Placement(-0.4, np.array([1.0, 0.0, 0.5]))
    pin = cons.pin(WRIST, (13, 17), grid.native_source)
    local = grid.to_window(pin, 4, place)
    assert local.get("hold") == (8 - 4, 12 - 4)  # 13 / 1.5 = 8.7 and 17 / 1.5 = 11.3: grid frames 8..12
    back = grid.to_take(local, 4, place)
    assert back.id == pin.id and back.get("hold") == (13, 17)
    assert np.allclose(back.get("points"), pin.get("points"), atol=2e-6)  # what the take shows, met
    moved = cons.pin(WRIST, (13, 17), grid.native_source + np.float32(0.1))  # a change of 10 cm held on 13..17
    edited = np.array(grid.source, np.float64)
    edited[8:13, WRIST] = place.to_world(np.asarray(grid.to_window(moved, 4, place).get("points")))
    shown = native_rows(grid.native_source, grid.source, 1.5, edited, np.arange(13, 18))[:, WRIST]
    assert np.allclose(shown, moved.get("points"), atol=2e-6)


def _between_grid_frames(s: Session) -> int:
    """The native frame between two 20 fps frames, in the take's middle third, where the wrist moves fastest."""
    joints, ratio = s.motion.joints, s._doc.ratio
    n = len(joints)
    speed = np.linalg.norm(np.diff(joints[:, WRIST], axis=0), axis=-1)
    frames = [f for f in range(n // 3, 2 * n // 3) if not (f / ratio).is_integer()]
    return max(frames, key=lambda f: speed[f - 1] + speed[f])


def test_a_takes_drag_between_grid_frames_is_met_there_in_the_session_the_export_and_a_project(
        tiny_prior, bandai_take, tmp_path):
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False) as s:
        frame = _between_grid_frames(s)
        to = s.motion.joints[frame, WRIST] + np.array([0.06, 0.08, -0.04])
        s.grab("right_wrist", frame)
        s.drag("right_wrist", frame, tuple(to))
        s.release("right_wrist", frame)
        s.wait(timeout=120)
        assert np.linalg.norm(s.motion.joints[frame, WRIST] - to) < MET_M
        (shown,) = [c for c in s.snapshot().constraints if c.kind == "drag"]
        assert shown.id == cons.drag_id(WRIST, frame) and shown.get("frame") == frame
        assert np.allclose(shown.get("to"), to, atol=1e-5)
        s.export_bvh(tmp_path / "out.bvh")
        s.save(tmp_path / "take.dno")
        s.wait()
        exported = take_joints(read_take(tmp_path / "out.bvh"), s.rig.fps)
        assert np.linalg.norm(exported[frame, WRIST] - to) < EXPORTED_M
        s.undo()
        s.wait()
        assert not s.snapshot().constraints
        s.redo()
        s.wait()
        assert [c.get("frame") for c in s.snapshot().constraints] == [frame]
    with Session.open(tmp_path / "take.dno", tiny_prior, autosave=False, threads=1) as r:
        r.wait()
        assert [c.id for c in r.snapshot().constraints] == [cons.drag_id(WRIST, frame)]
        assert np.linalg.norm(r.motion.joints[frame, WRIST] - to) < MET_M


def test_a_takes_drag_is_shown_at_the_cursor_while_its_window_is_not_fitted_yet(tiny_prior, bandai_take):
    from editing.worker import Gate

    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False,
                      gate=Gate()) as s:
        frame = _between_grid_frames(s)
        before = s.motion.joints.copy()
        to = before[frame, WRIST] + np.array([0.05, 0.05, 0.0])
        s.grab("right_wrist", frame)
        s.drag("right_wrist", frame, tuple(to))  # the worker waits at the gate: no window, no fit yet
        preview = s.snapshot().preview
        assert preview is not None and np.linalg.norm(preview.joints[frame, WRIST] - to) < 1e-4
        far = np.r_[: frame - 100, frame + 100: len(before)]
        assert np.array_equal(preview.joints[far], before[far])  # only the frames around the drag are reshaped
        s.release("right_wrist", frame)
        s.gate.open()
        s.wait(timeout=120)
        assert np.linalg.norm(s.motion.joints[frame, WRIST] - to) < MET_M


def test_a_takes_out_of_reach_drag_leaves_its_note_on_the_current_entry_and_keeps_its_frame(tiny_prior,
                                                                                            bandai_take):
    """The Optimizer panel shows a miss's reason from `Session.current_entry`: on a take, the entry of the
    window edited last (the session's own history stays empty there)."""
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False) as s:
        assert s.is_take and s.current_entry is None
        ratio, n = s._doc.ratio, s.motion.frames  # a frame the nearest grid frame does not map back to
        frame = next(f for f in range(n // 3, n) if round(round(f / ratio) * ratio) != f)
        to = s.motion.joints[frame, WRIST] + np.array([2.0, 0.5, 0.0])  # 2 m away: beyond arm and lean
        s.grab("right_wrist", frame)
        s.drag("right_wrist", frame, tuple(to))
        s.release("right_wrist", frame)
        s.wait()
        entry = s.current_entry
        assert entry is not None and entry.info.get("note", "").startswith("out of reach"), entry and entry.info
        assert s.history.current is None  # why the panel must not read the session's history on a take
        shown = s.snapshot().constraints  # moved onto the reach sphere, it keeps the native frame it was made at
        assert [c.label for c in shown] == [f"drag right_wrist @ {frame}"], [c.id for c in shown]
