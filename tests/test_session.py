"""Session behaviour on a tiny random prior: streaming, coalescing, superseding, cancel, undo, errors.

A `Gate` holds the worker between units of work (commands and DNO steps), so the interleavings
below are exact rather than timed.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from dno.evaluation.locality import limb_chain
from editing import EditError, Session, Settings
from editing import constraints as cons
from editing.drags import within_reach
from editing.problems import decode
from editing.worker import Gate

F = 16


@pytest.fixture
def session(tiny_session):
    """A tiny session (tests/conftest.py) holding a generated 16-frame motion; closed by tiny_session."""
    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.wait()
    return s


def test_generate_commits_one_entry_with_the_decoded_motion(session):
    snap = session.snapshot()
    assert snap.labels == ("generate motion (seed 3, 16 frames)",) and snap.index == 0 and not snap.busy
    assert snap.motion.joints.shape == (F, 22, 3) and snap.preview is None
    again = decode(session.prior, session.history.current.z, session.history.current.settings)
    # another torch thread count sums in another order: equal to float32 rounding, not bit for bit
    assert np.allclose(again.joints, snap.motion.joints, atol=1e-5)


def test_a_drag_streams_steps_to_listeners_and_commits_once(session, tiny_session):
    seen, done = [], threading.Event()

    def listen(e):
        seen.append((e.kind, e.snapshot.step, e.snapshot.last_step is not None))
        if e.kind == "commit":
            done.set()

    session.add_listener(listen)
    cid = session.drag("right_wrist", frame=8, to=(0.3, 1.2, 0.2))
    session.wait()
    assert done.is_set() and cid == "drag:right_wrist@8"
    kinds = [k for k, _, _ in seen]
    assert kinds.count("commit") == 1 and kinds.count("step") == tiny_session.RUN_STEPS + 1  # the start, then each step
    assert [s for k, s, i in seen if k == "step" and i] == [1, 2, 3]
    entry = session.history.current
    assert entry.label == "drag right_wrist @ 8" and entry.info["reason"] == "steps"
    assert [c.id for c in entry.constraints] == [cid]


def test_undo_restores_a_latent_whose_motion_equals_what_was_shown_at_commit(session):
    shown = {}
    session.add_listener(lambda e: shown.__setitem__(e.snapshot.serial, e.snapshot.motion.joints)
                         if e.kind == "commit" else None)
    session.drag("left_wrist", 4, (0.2, 1.0, 0.3))
    session.set_root_path([10], [(0.1, 0.4)])
    session.wait()
    serials = [e.serial for e in session.history.entries]
    session.undo()
    session.wait()
    assert np.array_equal(session.motion.joints, shown[serials[1]])
    session.undo()
    session.redo()
    session.redo()
    session.wait()
    assert np.array_equal(session.motion.joints, shown[serials[2]]) and session.snapshot().index == 2


def test_drag_updates_on_the_same_handle_coalesce_into_one_run(tiny_session):
    s = tiny_session(Gate())
    s.generate(seed=1, frames=F)
    tiny_session.allow(s, 1)
    s.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    tiny_session.allow(s, 2)  # the command and one step
    s.drag("right_wrist", 8, (0.4, 1.2, 0.2))  # the mouse moved on
    s.drag("right_wrist", 8, (0.5, 1.1, 0.2))
    # both updates fold in; the budget restarts at each, so not done yet
    tiny_session.allow(s, 2 + tiny_session.RUN_STEPS - 1)
    assert s.snapshot().busy and len(s.history.entries) == 1
    tiny_session.allow(s, 1)
    assert len(s.history.entries) == 2 and not s.snapshot().busy
    (c,) = s.history.current.constraints
    start = decode(s.prior, s.history.entries[0].z, s.history.entries[0].settings).joints
    assert c.get("to") == within_reach(cons.drag(21, 8, (0.5, 1.1, 0.2)), start)[0].get("to")  # within the arm's reach
    s.close()


def test_a_different_edit_supersedes_the_running_one_and_both_are_kept(tiny_session):
    s = tiny_session(Gate())
    s.generate(seed=1, frames=F)
    s.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    tiny_session.allow(s, 3)  # generate, start the drag, one step
    s.drag("left_foot", 2, (0.1, 0.0, 0.1))
    tiny_session.allow(s, 1)
    assert s.history.labels()[1:] == ["drag right_wrist @ 8"] and s.history.current.info["reason"] == "superseded"
    tiny_session.allow(s, 100)
    assert s.history.labels()[1:] == ["drag right_wrist @ 8", "drag left_foot @ 2"]
    assert [c.id for c in s.history.current.constraints] == ["drag:right_wrist@8", "drag:left_foot@2"]
    s.close()


def test_cancel_drops_the_running_edit_and_the_queue_leaving_the_committed_state(tiny_session):
    s = tiny_session(Gate())
    s.generate(seed=1, frames=F)
    tiny_session.allow(s, 1)
    before = s.motion.joints
    s.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    tiny_session.allow(s, 2)
    assert s.snapshot().preview is not None
    s.undo()
    s.drag("head", 3, (0.0, 1.7, 0.3))
    assert s.cancel() == 2
    tiny_session.allow(s, 100)
    snap = s.snapshot()
    assert len(s.history.entries) == 1 and snap.preview is None and not snap.busy
    assert np.array_equal(snap.motion.joints, before) and snap.constraints == ()
    s.close()


def test_errors_are_clear_and_leave_the_session_unchanged(session):
    before = session.snapshot()
    with pytest.raises(EditError, match="unknown joint"):
        session.drag("tail", 3, (0, 1, 0))
    with pytest.raises(EditError, match="frame 99 is outside"):
        session.drag("head", 99, (0, 1, 0))
    with pytest.raises(EditError, match="finite"):
        session.drag("head", 3, (0, np.inf, 0))
    session.remove_constraint("drag:nothing@1")
    with pytest.raises(EditError, match="no constraint 'drag:nothing@1'"):
        session.wait()
    session.import_motion("/nonexistent/walk.bvh")
    with pytest.raises(EditError, match="no such file"):
        session.wait()
    session.generate(frames=500)
    with pytest.raises(EditError, match="2..64 frames"):
        session.wait()
    after = session.snapshot()
    assert after.labels == before.labels and np.array_equal(after.motion.joints, before.motion.joints)
    assert "frames" in after.error


def test_a_non_finite_result_is_refused(session):
    before = session.snapshot().labels
    session.set_root_path([3], [(1e30, 0.0)])  # finite, but its squared distance overflows float32
    with pytest.raises(EditError, match="non-finite"):
        session.wait()
    assert session.snapshot().labels == before and np.all(np.isfinite(session.motion.joints))


def test_a_drag_far_out_of_reach_is_projected_onto_the_reach_limit(session):
    session.drag("head", 3, (1e30, 0.0, 0.0))  # unreachable: the head goes as far as its neck lets it
    session.wait()
    (c,) = [c for c in session.history.current.constraints if c.kind == "drag"]
    assert session.history.current.info["projected"] and np.all(np.abs(c.get("to")) < 10.0)
    assert np.all(np.isfinite(session.motion.joints))


def test_pins_keyframes_toggles_and_removal(session):
    pin = session.pin("left_foot", (0, 5))
    key = session.set_keyframe(9)
    session.wait()
    assert session.history.current.z.tobytes() == session.history.entries[0].z.tobytes()  # recorded, not run
    session.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    session.toggle_constraint(pin)
    session.remove_constraint(key)
    session.wait()
    ids = {c.id: c.enabled for c in session.history.current.constraints}
    assert ids == {pin: False, "drag:right_wrist@8": True}
    ob = session.add_obstacle((0.3, 0.3), 0.2)
    session.move_obstacle(ob, (0.4, 0.3))
    session.wait()
    (c,) = [c for c in session.history.current.constraints if c.kind == "obstacle"]
    assert c.get("center") == (0.4, 0.3) and c.get("radius") == 0.2


def test_whole_motion_tasks_run_to_the_end_before_the_next_command(session, tiny_session):
    session.configure(task_gn_iterations=8, task_warp_steps=0)  # the long run and its Gauss-Newton polish
    session.inbetween(frames=12)
    session.drag("head", 3, (0.0, 1.6, 0.2))  # queued behind the task, not superseding it
    session.wait()
    entries = session.history.entries
    assert [e.label for e in entries[1:]] == ["in-between (12 frames)", "drag head @ 3"]
    # the DNO steps, then Gauss-Newton steps on the key poses (at most task_gn_iterations, fewer if stuck)
    assert entries[1].info["reason"] == "steps"
    steps = tiny_session.RUN_STEPS
    assert steps < entries[1].info["steps"] <= steps + 8
    assert [c.id for c in entries[1].constraints] == ["key@0", "key@11"]
    session.complete(["pelvis", "head"])
    session.refine()
    session.blend(session.motion.joints[:8], window=4)
    session.wait()
    assert session.motion.frames == 20 and len(session.history.entries) == 6


def test_refine_shows_the_prior_motion_with_smooth_offsets_back_onto_the_motion_it_refined(session):
    before = session.motion.joints
    session.refine()
    session.wait()
    entry = session.history.entries[-1]
    assert entry.label == "refine" and entry.settings.detail is not None
    plain = decode(session.prior, entry.z, entry.settings.without_detail()).joints
    shown = session.motion.joints
    np.testing.assert_allclose(shown, plain + entry.settings.detail.offsets, atol=1e-5)
    err = lambda a: float(np.linalg.norm(a - before, axis=-1).mean())  # noqa: E731
    assert err(shown) < err(plain)  # the offsets bring the slow part of the difference back
    assert entry.info["warp_cm"] > 0 and 0 < entry.info["objective_cm"] < 100 * err(plain) * 2


def test_import_save_open_and_export(session, tmp_path, tiny_session, tiny_prior_of):
    session.export_bvh(tmp_path / "m.bvh")
    session.export_npy(tmp_path / "m.npy")
    session.export_npy(tmp_path / "f.npy", features=True)
    session.save(tmp_path / "p")
    session.wait()
    assert (tmp_path / "p.dno").exists() and session.project == tmp_path / "p.dno"
    assert np.load(tmp_path / "m.npy").shape == (F, 22, 3) and np.load(tmp_path / "f.npy").shape == (F, 263)
    session.import_motion(tmp_path / "m.npy")
    session.wait()
    current = session.history.current
    assert current.label == "import m.npy" and current.info["steps"] == tiny_session.RUN_STEPS
    s2 = Session.open(tmp_path / "p.dno", session.prior, threads=1, autosave=False)
    s2.wait()
    assert s2.snapshot().labels == session.snapshot().labels[:1]
    assert np.array_equal(s2.history.current.z, session.history.entries[0].z)
    s2.close()
    other = tiny_prior_of(5)
    s3 = Session.open(tmp_path / "p.dno", other, threads=1, autosave=False)
    with pytest.raises(EditError, match="made with prior"):
        s3.wait()
    assert s3.snapshot().labels == ()
    s3.close()


def test_grab_prefetches_the_gauss_newton_jacobian_for_the_drag(session, monkeypatch):
    import dno.optim.run as run

    calls = []
    real = run.jacobian
    monkeypatch.setattr(run, "jacobian", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    session.grab("right_wrist", 8)
    session.wait()
    assert len(calls) == 1 and len(session.history.entries) == 1  # a hint changes nothing
    first = {}
    session.add_listener(lambda e: first.setdefault("n", len(calls)) if e.snapshot.last_step is not None else None)
    session.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    session.wait()
    assert first["n"] == 1  # the first streamed step used the prefetched Jacobian
    assert session.history.current.label == "drag right_wrist @ 8"


def test_a_grabbed_drag_gesture_is_one_undo_step_however_often_it_commits(session):
    session.grab("right_wrist", 8)
    for k in range(3):
        session.drag("right_wrist", 8, (0.1 * k, 1.2, 0.2))
        session.wait()  # each update converges (3 steps) and commits before the next
    assert session.snapshot().labels[1:] == ("drag right_wrist @ 8",)
    (c,) = session.history.current.constraints
    assert c.get("to") == (0.2, 1.2, 0.2) or session.history.current.info["projected"]  # or its reach limit
    session.drag("left_wrist", 4, (0.0, 1.0, 0.3))  # another handle: the gesture is over
    session.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    session.wait()
    assert len(session.history.entries) == 4
    session.undo()
    session.undo()
    session.undo()
    session.wait()
    assert session.snapshot().index == 0


def test_a_gestures_run_after_its_first_commit_carries_the_motion_before_the_gesture(session):
    """The ghost of a drag that settled, committed and then moved again is the motion before the gesture, not
    the gesture's own first commit (the app takes it from `Snapshot.before`)."""
    original = session.snapshot().motion.joints.copy()
    busy = []
    session.add_listener(lambda e: busy.append(e.snapshot) if e.snapshot.busy else None)
    session.grab("right_wrist", 8)
    session.drag("right_wrist", 8, (0.1, 1.2, 0.2))
    session.wait()  # the first run commits: the gesture's entry
    first = [s.before for s in busy]
    committed = session.snapshot().motion.joints.copy()
    assert not np.allclose(committed, original)
    busy.clear()
    session.drag("right_wrist", 8, (0.2, 1.2, 0.2))  # the same gesture again: its run amends that entry
    session.wait()
    assert first and all(b is None for b in first)  # before the first commit: the UI's own motion is the one
    assert busy and all(s.before is not None and np.array_equal(s.before.joints, original) for s in busy)
    assert session.snapshot().before is None and len(session.history.entries) == 2  # idle; one entry
    busy.clear()
    session.drag("left_wrist", 4, (0.0, 1.0, 0.3))  # another handle: the gesture is over
    session.wait()
    assert busy and all(s.before is None for s in busy)


def test_set_weight_reoptimises_an_enabled_constraint_and_is_one_undo_step(session):
    cid = session.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    session.wait()
    before = len(session.history.entries)
    z_before = session.history.current.z.copy()
    session.set_weight(cid, 4.0)
    session.wait()
    (c,) = session.history.current.constraints
    assert c.weight == 4.0 and len(session.history.entries) == before + 1
    assert not np.array_equal(session.history.current.z, z_before)  # it ran again
    session.undo()
    session.wait()
    assert session.history.current.constraints[0].weight == 1.0
    with pytest.raises(EditError, match="weight"):
        session.set_weight(cid, -2.0)
    session.set_weight("pin:nothing@0-0", 2.0)
    with pytest.raises(EditError, match="no constraint"):
        session.wait()


def test_an_import_keeps_what_the_fit_misses_so_it_shows_and_edits_the_captured_motion(tmp_path, tiny_session):
    from editing.files import prepare_joints
    from tests import synth

    joints = prepare_joints(synth.motion(F, 4), "synthetic", F)
    s = tiny_session()
    s.import_motion(joints, label="capture")
    s.wait()
    entry = s.history.current
    assert entry.settings.detail is not None and entry.info["fit_cm"] > 1.0  # the tiny prior fits it badly
    np.testing.assert_allclose(s.motion.joints, joints, atol=1e-5)  # shown exactly all the same
    s.drag("right_wrist", 8, tuple(joints[8, 21] + [0.0, 0.05, 0.0]))
    s.wait()
    edited = s.history.current
    # a drag keeps the captured body outside the dragged arm exactly (its pose is the document's detail)
    outside = [j for j in range(22) if j not in limb_chain(21)]
    np.testing.assert_allclose(s.motion.joints[:, outside], joints[:, outside], atol=1e-4)
    shown = s.motion.joints.copy()
    s.save(tmp_path / "p")
    s.undo()
    s.wait()
    np.testing.assert_allclose(s.motion.joints, joints, atol=1e-5)
    s2 = Session.open(tmp_path / "p.dno", s.prior, threads=1, autosave=False)
    s2.wait()
    assert s2.history.current.settings.detail == edited.settings.detail
    np.testing.assert_array_equal(s2.motion.joints, shown)  # the project restores the edited motion bit for bit
    s2.generate(seed=1, frames=F)
    s2.wait()
    assert s2.history.current.settings.detail is None  # a new motion has no imported detail
    s2.close()
    plain = tiny_session()
    plain.configure(keep_detail=False)
    plain.import_motion(joints, label="capture")
    plain.wait()
    assert plain.history.current.settings.detail is None
    assert np.abs(plain.motion.joints - joints).max() > 0.01
    plain.close()
    s.close()


def test_a_project_with_damaged_detail_offsets_is_refused_with_a_clear_error(tmp_path, tiny_session):
    import zipfile

    from editing.files import load_project, prepare_joints
    from tests import synth

    s = tiny_session()
    s.import_motion(prepare_joints(synth.motion(F, 5), "synthetic", F), label="capture")
    s.save(tmp_path / "p")
    s.wait()
    s.close()
    with zipfile.ZipFile(tmp_path / "p.dno") as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    name = next(n for n in files if n.startswith("detail/"))
    with zipfile.ZipFile(tmp_path / "bad.dno", "w") as zf:
        for n, data in files.items():
            zf.writestr(n, data if n != name else files[name][:-8] + b"\0" * 8)
    with pytest.raises(EditError, match="damaged"):
        load_project(tmp_path / "bad.dno")


def test_an_inbetween_in_the_editor_meets_its_key_tolerance(tiny_prior):
    """Without the warp (task_warp_steps 0) on the tiny prior: an in-between from the current motion's first
    pose to its last one moved 10 cm starts from the current latent and ends within the task tolerance at
    the keys, by Gauss-Newton steps (a DNO-only run takes hundreds of steps)."""
    s = Session(tiny_prior, settings=Settings(ddim_steps=2).with_edit(task_warp_steps=0), threads=1, autosave=False)
    try:
        s.generate(seed=3, frames=F)
        s.wait()
        start, end = s.motion.joints[0], s.motion.joints[-1] + np.array([0.1, 0.0, 0.0], np.float32)
        s.inbetween(start, end, seed=1)
        s.wait()
        info, tol = s.history.current.info, s.settings.edit.task_tol_cm
        assert info["reason"] == "tol" and info["objective_cm"] <= tol
        assert info["steps"] <= s.settings.edit.task_gn_iterations
        keys = np.linalg.norm(s.motion.joints[[0, -1]] - np.stack([start, end]), axis=-1)
        assert np.sqrt(np.mean(keys ** 2)) * 100 <= tol
    finally:
        s.close()


def test_releasing_a_drag_commits_it_after_the_step_in_flight(tiny_session):
    # a long settle and many steps: without the release the drag would still be running
    s = tiny_session(Gate())
    s.configure(max_steps=1000, settle_s=1000.0)
    s.generate(seed=1, frames=F)
    s.grab("right_wrist", 8)
    s.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    tiny_session.allow(s, 4)  # generate, grab, start the drag, one step
    assert s.snapshot().busy and s.history.labels()[1:] == []
    s.release("right_wrist", 8)
    tiny_session.allow(s, 1)
    assert not s.snapshot().busy and s.history.labels()[1:] == ["drag right_wrist @ 8"]
    assert s.history.current.info["reason"] == "released"
    s.release("right_wrist", 8)  # a release with no running drag changes nothing
    tiny_session.allow(s, 1)
    assert s.history.labels()[1:] == ["drag right_wrist @ 8"]
    s.close()
