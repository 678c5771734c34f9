"""Long takes (editing.take_document, dno.optim.windows): a take longer than the prior's window opens
without a fit, an edit fits and changes only the window around it (blended, no seam), frames farther
away keep their bits, undo / redo walk the edits of all windows, export goes back onto the source rig."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest

from dno.motion.take import read_take, take_joints, write_take
from dno.optim.windows import Placement, blend, blend_weights, core, pick_window, window_grid
from editing import EditConfig, EditError, Session, Settings, take_document

WRIST = 21


@pytest.fixture
def take_session(tiny_prior, bandai_take):
    """A session on a Bandai take (several tiny-prior windows of 64 frames), 3-step runs."""
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    s = Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False, threads=1)
    yield s
    s.close()


# --- windows ----------------------------------------------------------------------------------

def test_the_grid_covers_the_take_with_half_overlapping_windows():
    grid = window_grid(500, 196)
    assert grid[0] == (0, 196) and grid[-1] == (304, 500) and all(b - a == 196 for a, b in grid)
    assert all(grid[i + 1][0] - grid[i][0] <= 98 for i in range(len(grid) - 1))
    assert window_grid(150, 196) == ((0, 150),)
    for f in range(500):  # every frame lies in some window's core
        assert any(core(w, 500)[0] <= f < core(w, 500)[1] for w in grid)


def test_blend_weights_rise_smoothly_and_leave_other_frames_bit_exact():
    w = blend_weights((100, 296), 1000)
    assert w.shape == (196,) and w.min() > 0 and w[20:176].min() == 1.0
    assert np.all(np.diff(w[:21]) > 0) and w[0] < 0.03  # a raised cosine from almost 0
    assert blend_weights((0, 196), 1000)[0] == 1.0  # no fade at the take's own start
    base = np.random.default_rng(0).normal(size=(1000, 22, 3)).astype(np.float32)
    delta = np.zeros((196, 22, 3))
    delta[50:60] = 0.1
    out = blend(base, [(100, w, delta)])
    assert np.array_equal(out[:150], base[:150]) and np.array_equal(out[160:], base[160:])
    assert np.allclose(out[150:160], base[150:160] + 0.1, atol=1e-6)


def test_an_edit_goes_to_the_window_whose_core_holds_it():
    grid = window_grid(1000, 196)
    k = pick_window(grid, [400], 1000)
    assert core(grid[k], 1000)[0] <= 400 < core(grid[k], 1000)[1]
    near = [i for i in range(len(grid)) if core(grid[i], 1000)[0] <= 400 < core(grid[i], 1000)[1]]
    assert pick_window(grid, [400], 1000, fitted={near[0]}) == near[0]  # a fitted window is reused
    with pytest.raises(ValueError, match="split it"):
        pick_window(grid, list(range(100, 400)), 1000)


def test_placement_round_trips_and_puts_frame_0_canonical(synth_walk):
    joints = synth_walk + np.array([3.0, 0.0, -2.0])
    p = Placement.canonical(joints)
    local = p.to_local(joints)
    assert np.allclose(local[0, 0, [0, 2]], 0.0, atol=1e-9)
    assert np.allclose(p.to_world(local), joints, atol=1e-6)


# --- the session on a take --------------------------------------------------------------------

def test_a_long_take_opens_ready_with_its_joints_and_no_fit(take_session, bandai_take):
    take = read_take(bandai_take)
    snap = take_session.snapshot()
    assert not take_session.busy and snap.labels == (f"open {take.source}",)
    assert np.array_equal(take_session.motion.joints, take_joints(take, 30.0))  # the file's frames, at its rate
    assert take_session.rig.fps == 30.0 and take_session.rig.edit_fps == 20
    assert take_session._doc.frames > take_session.rig.max_frames  # longer than one window
    assert take_session._doc.windows == {}  # nothing fitted up front


def _drag(s: Session, frame: int, up: float = 0.2) -> np.ndarray:
    to = s.motion.joints[frame, WRIST] + np.array([0.0, up, 0.0])
    s.drag("right_wrist", frame, tuple(to))
    s.wait()
    return to


def test_an_edit_changes_only_its_window_and_blends_in(take_session):
    s = take_session
    shown = s.motion
    before = shown.joints.copy()
    frame = s.motion.frames // 2
    _drag(s, frame)
    after = s.motion.joints
    (w,) = s._doc.windows.values()
    ratio = s._doc.ratio  # native frames per 20 fps frame: the window's change reaches native frames between
    first = int(np.floor((w.start - 1) * ratio)) + 1 if w.start > 0 else 0  # its neighbours' 20 fps frames
    last = int(np.ceil(w.stop * ratio)) - 1 if w.stop < s._doc.frames else s.motion.frames - 1
    assert first <= frame <= last and w.stop - w.start <= s.rig.max_frames
    assert np.array_equal(after[:first], before[:first]) and np.array_equal(after[last + 1:], before[last + 1:])
    assert np.abs(after[frame] - before[frame]).max() > 0.01  # the edit reached the take
    change = np.linalg.norm(after - before, axis=-1).max(axis=1)[first:last + 1]
    assert change[0] < 0.05 * change.max() + 1e-6  # faded in at the window's edge: no step
    assert s.snapshot().labels[-1].startswith("drag right_wrist")
    assert "features" not in vars(shown) and "features" not in vars(s.motion)  # never the whole take's (slow)


def test_a_cancel_stops_a_windows_fit_and_keeps_nothing_of_it(take_session, monkeypatch):
    monkeypatch.setattr(take_document, "WINDOW_FIT_STEPS", 3)  # a fit of several steps (the default has none)
    s = take_session
    before = s.motion.joints.copy()
    kinds: list[str] = []

    def cancel_at_the_fits_first_step(event) -> None:
        kinds.append(event.kind)
        if event.kind == "step" and "cancel" not in kinds:
            s.cancel()

    remove = s.add_listener(cancel_at_the_fits_first_step)
    frame = s.motion.frames // 2
    s.drag("right_wrist", frame, tuple(before[frame, WRIST] + [0.0, 0.2, 0.0]))
    s.wait()
    remove()
    assert "cancel" in kinds and "commit" not in kinds and not s._doc.windows  # the fit stopped, nothing kept
    assert np.array_equal(s.motion.joints, before) and s.snapshot().error is None
    _drag(s, frame)  # the next edit there fits the window again and commits
    assert len(s._doc.windows) == 1 and np.abs(s.motion.joints[frame] - before[frame]).max() > 0.01


def test_a_release_commits_a_takes_drag_at_once_with_the_wrist_at_the_target(tiny_prior, bandai_take):
    edit = EditConfig(max_steps=500, tol_cm=0.0, fit_steps=3, settle_s=600.0)  # unreleased, it would run on
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False) as s:
        doc = s._doc
        k = doc.grid20.to20(s.motion.frames // 2) // 2 * 2  # a 20 fps frame on a native one (30 fps: the even ones)
        frame = doc.grid20.to_native(k)
        assert frame == k * doc.ratio  # the drag is met at the dragged frame itself
        to = s.motion.joints[frame, WRIST] + np.array([0.05, 0.1, 0.0])
        s.grab("right_wrist", frame)
        s.drag("right_wrist", frame, tuple(to))
        s.release("right_wrist", frame)
        s.wait(timeout=120)
        (w,) = doc.windows.values()
        assert w.doc.history.current.info["reason"] == "released" and w.doc.active is None
        assert np.linalg.norm(s.motion.joints[frame, WRIST] - to) < 0.01
        assert s.snapshot().labels[-1].startswith("drag right_wrist")


def test_a_takes_gesture_run_after_its_first_commit_carries_the_take_before_the_gesture(tiny_prior, bandai_take):
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3, settle_s=0.0)  # each drag runs 3 steps and commits
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False) as s:
        frame = s.motion.frames // 2
        original = s.snapshot().motion.joints.copy()
        busy = []
        s.add_listener(lambda e: busy.append(e.snapshot) if e.snapshot.busy else None)
        s.grab("right_wrist", frame)
        s.drag("right_wrist", frame, tuple(original[frame, WRIST] + [0.05, 0.1, 0.0]))
        s.wait(timeout=120)
        assert busy and all(b.before is None for b in busy)
        busy.clear()
        s.drag("right_wrist", frame, tuple(original[frame, WRIST] + [0.05, 0.15, 0.0]))  # the same gesture
        s.wait(timeout=120)
        assert busy and all(b.before is not None and np.array_equal(b.before.joints, original) for b in busy)
        assert s.snapshot().labels[-1].startswith("drag right_wrist") and len(s.snapshot().labels) == 2


def test_a_window_update_gives_the_whole_take_values_bit_for_bit(take_session):
    s, doc = take_session, take_session._doc
    middle = sum(doc.grid[2]) // 2  # window 2, then 1 (in its core, not 2's: they overlap), then 2 again
    for frame20 in (middle, doc.grid[2][0] - 12, middle + 3):
        _drag(s, doc.grid20.to_native(frame20), up=0.1)
    s.undo()
    s.wait()
    assert sorted(doc.windows) == [1, 2] and doc.grid[1][1] > doc.grid[2][0]
    whole = doc._compose()
    assert np.array_equal(doc.motion.joints, whole)
    assert np.array_equal(doc.shown.joints.view(np.int32), doc.native(whole).joints.view(np.int32))


def test_a_grab_prepares_no_jacobian_when_its_drag_is_queued_already(tiny_prior, bandai_take, monkeypatch):
    from editing import document
    from editing.worker import Gate

    prepared = []
    real = document.prefetch
    monkeypatch.setattr(document, "prefetch", lambda *a: prepared.append(a[2].residuals is not None) or real(*a))
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False,
                      gate=Gate()) as s:
        frame = s._doc.grid20.to_native(s._doc.frames // 2 // 2 * 2)  # on a 20 fps frame: drags of 3 point rows
        s.grab("right_wrist", frame)  # the worker waits at the gate: the drag and release queue behind the grab
        s.drag("right_wrist", frame, tuple(s.motion.joints[frame, WRIST] + [0.0, 0.1, 0.0]))
        s.release("right_wrist", frame)
        s.gate.open()
        s.wait()
        assert not any(prepared) and s.snapshot().labels[-1].startswith("drag right_wrist")
        s.grab("right_wrist", frame + 3)  # alone: its Jacobian is prepared while the user has not moved
        s.wait()
        assert prepared[-1]


def test_undo_redo_walk_the_edits_of_every_window(take_session):
    s = take_session
    source = s.motion.joints.copy()
    _drag(s, 40)
    one = s.motion.joints.copy()
    _drag(s, s.motion.frames - 40)
    two = s.motion.joints.copy()
    assert len(s._doc.windows) == 2 and s.snapshot().index == 2
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, one)
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, source) and not s.snapshot().can_undo
    s.redo()
    s.redo()
    s.wait()
    assert np.array_equal(s.motion.joints, two)


def test_export_goes_onto_the_source_rig_with_untouched_frames_exact(take_session, bandai_take, tmp_path):
    s = take_session
    frame = s.motion.frames // 2
    to = _drag(s, frame)
    s.export_bvh(tmp_path / "out.bvh")
    s.export_bvh(tmp_path / "t2m.bvh", rig="t2m")
    s.export_npy(tmp_path / "out.npy")
    s.wait()
    source, out = read_take(bandai_take), read_take(tmp_path / "out.bvh")
    write_take(tmp_path / "unedited.bvh", source)
    unedited = read_take(tmp_path / "unedited.bvh")  # the writer's own precision (9 decimals for Bandai's 6 digits)
    assert out.names == source.names and out.channels == source.channels and out.frame_time == source.frame_time
    assert out.num_frames == source.num_frames
    w = next(iter(s._doc.windows.values()))
    native = list(range(s._doc.grid20.to_native(w.start) - 1))
    assert np.array_equal(out.values[native], unedited.values[native])  # the source's values, as the writer writes them
    assert np.abs(out.values[native] - source.values[native]).max() < 1e-9
    edited = take_joints(out, 30.0)
    assert np.linalg.norm(edited[frame, WRIST] - s.motion.joints[frame, WRIST]) < 0.03
    before = take_joints(source, 30.0)[frame, WRIST]
    assert np.linalg.norm(s.motion.joints[frame, WRIST] - to) < np.linalg.norm(before - to)
    assert np.load(tmp_path / "out.npy").shape == (source.num_frames, source.num_joints, 3)
    assert read_take(tmp_path / "t2m.bvh").num_joints == 22


def test_whole_motion_tasks_are_refused_on_a_take(take_session):
    take_session.generate(frames=16)
    with pytest.raises(EditError, match="long take"):
        take_session.wait()
    with pytest.raises(EditError, match="rig must be"):
        take_session.export_bvh("x.bvh", rig="mixamo")


def test_a_take_project_stores_the_take_by_path_and_hash_and_reopens_the_edits(take_session, tiny_prior, bandai_take,
                                                                             tmp_path):
    s = take_session
    _drag(s, 40)
    _drag(s, s.motion.frames - 40)
    s.undo()
    s.save(tmp_path / "take.dno")
    s.wait()
    with zipfile.ZipFile(tmp_path / "take.dno") as zf:
        names = zf.namelist()
        doc = json.loads(zf.read("project.json"))
    assert doc["take"]["path"] == str(bandai_take.resolve()) and len(doc["take"]["sha256"]) == 64
    assert not any(n.endswith((".bvh", ".bvh.gz")) for n in names)  # no copy of the take
    with Session.open(tmp_path / "take.dno", tiny_prior, autosave=False, threads=1) as r:
        r.wait()
        assert np.array_equal(r.motion.joints, s.motion.joints)
        assert r.snapshot().labels == s.snapshot().labels and r.snapshot().index == 1
        r.redo()
        r.wait()
        assert r.snapshot().index == 2


def test_a_take_project_refuses_a_changed_take(take_session, tiny_prior, bandai_take, tmp_path):
    copy = tmp_path / "take.bvh"
    write_take(copy, read_take(bandai_take))
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(copy, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False, threads=1) as s:
        _drag(s, 40)
        s.save(tmp_path / "take.dno")
        s.wait()
    copy.write_text(copy.read_text().replace("Frame Time", "Frame  Time", 1))
    with pytest.raises(EditError, match="has changed since"):
        Session.open(tmp_path / "take.dno", tiny_prior, autosave=False)


def test_a_crashed_take_session_is_recovered_from_its_autosave(tiny_prior, bandai_take, tmp_path):
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    s = Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit),
                     autosave=tmp_path / "a.dno.autosave", threads=1)
    _drag(s, 40)
    expected = s.motion.joints.copy()
    s.close(keep_autosave=True)  # as a crash leaves it
    with Session.recover(tmp_path / "a.dno.autosave", tiny_prior, autosave=False, threads=1) as r:
        r.wait()
        assert np.array_equal(r.motion.joints, expected) and r.snapshot().can_undo


def test_pins_keyframes_and_a_root_path_act_in_their_window_in_the_files_frames(take_session):
    s = take_session
    n = s.motion.frames
    pin = s.pin("left_ankle", (60, 70))
    key = s.set_keyframe(n - 50)
    s.wait()
    ids = {c.id for c in s.snapshot().constraints}
    assert {pin, key} <= ids
    shown = {c.id: c for c in s.snapshot().constraints}
    assert tuple(shown[pin].get("hold")) == (60, 70) or abs(shown[pin].get("hold")[0] - 60) <= 1  # file frames
    frames = list(range(100, 130, 3))
    points = [tuple(s.motion.joints[f, 0, [0, 2]] + [0.1, 0.0]) for f in frames]
    s.set_root_path(frames, points)
    s.wait()
    assert "path" in {c.id for c in s.snapshot().constraints}
    s.remove_constraint(pin)
    s.wait()
    assert pin not in {c.id for c in s.snapshot().constraints}


def test_an_unknown_naming_is_refused_with_the_joints_it_needs(tmp_path, tiny_prior, bandai_take):
    take = read_take(bandai_take)
    renamed = dataclasses.replace(take, names=tuple(f"bone{i}" for i in range(take.num_joints)))
    write_take(tmp_path / "odd.bvh", renamed)
    with pytest.raises(EditError, match="pelvis"):
        Session.open(tmp_path / "odd.bvh", tiny_prior, autosave=False, as_take=True)
