"""Refining a long take (editing.take_refine): every window in turn, one undo step; undo and redo exact, a cancel
keeps the windows refined so far, a project keeps the step."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from dno.optim.offsets import FALLBACK_SIGMA
from editing import EditConfig, EditError, Session, Settings
from editing.take_project import _indices

WRIST = 21


@pytest.fixture
def take_session(tiny_prior, bandai_take):
    """A session on a Bandai take (4 tiny-prior windows of 64 frames), 6-step tasks."""
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3, task_steps=6)
    s = Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False, threads=1)
    yield s
    s.close()


def test_a_take_is_refined_window_by_window_as_one_undo_step(take_session):
    s = take_session
    source = s.motion.joints.copy()
    seen: list[tuple[int, int]] = []
    remove = s.add_listener(lambda e: seen.append(e.snapshot.seed_of) if e.kind == "step" and e.snapshot.seed_of
                            else None)
    s.refine()
    s.wait()
    remove()
    doc = s._doc
    n = len(doc.grid)
    assert n > 2 and sorted(doc.windows) == list(range(n))  # every window fitted and refined
    assert s.snapshot().labels[1].startswith(f"refine take ({n} windows") and s.snapshot().index == 1
    assert sorted(set(seen)) == [(k, n) for k in range(1, n + 1)]  # the progress says which window runs
    refined = s.motion.joints.copy()
    change = np.linalg.norm(refined - source, axis=-1).max(axis=1)
    assert change.min() > 0  # the tiny prior remakes every frame
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, source) and not s.snapshot().can_undo  # one step undoes every window
    s.redo()
    s.wait()
    assert np.array_equal(s.motion.joints, refined) and s.snapshot().index == 1


def test_windows_refine_the_take_as_it_was_and_blend_by_their_weights(take_session):
    """The tiny prior makes no motion of the take, so every window comes back smoothed (the fallback): the take
    is then the whole take smoothed once, not an overlap smoothed twice, up to each window's own ends."""
    s = take_session
    s.refine()
    s.wait()
    doc = s._doc
    n = len(doc.grid)
    assert s.snapshot().labels[1] == f"refine take ({n} windows, {n} smoothed)"
    once = gaussian_filter1d(np.asarray(doc.source, np.float64), FALLBACK_SIGMA, axis=0, mode="nearest")
    off = np.linalg.norm(np.asarray(doc.motion.joints) - once, axis=-1).max(-1)
    twice = np.linalg.norm(gaussian_filter1d(once, FALLBACK_SIGMA, axis=0, mode="nearest") - once, axis=-1).max(-1)
    assert off.mean() < 0.001 and off.max() < 0.01 and twice.mean() > 0.01


def test_a_refine_after_a_drag_keeps_the_drag_as_its_own_step(take_session):
    s = take_session
    source = s.motion.joints.copy()
    frame = 40
    s.drag("right_wrist", frame, tuple(source[frame, WRIST] + [0.0, 0.2, 0.0]))
    s.wait()
    dragged = s.motion.joints.copy()
    s.refine()
    s.wait()
    assert s.snapshot().labels[1].startswith("drag right_wrist") and s.snapshot().labels[2].startswith("refine take")
    refined = s.motion.joints.copy()
    # the window the drag fitted refines what the take shows there, the drag included: the wrist stays up
    assert np.linalg.norm(refined[frame, WRIST] - dragged[frame, WRIST]) < \
        np.linalg.norm(refined[frame, WRIST] - source[frame, WRIST])
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, dragged)
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, source)
    s.redo()
    s.redo()
    s.wait()
    assert np.array_equal(s.motion.joints, refined)


def test_a_cancelled_refine_keeps_the_windows_refined_so_far_as_one_step(take_session):
    s = take_session
    source = s.motion.joints.copy()
    kinds: list[str] = []

    def cancel_in_the_second_window(event) -> None:
        kinds.append(event.kind)
        if event.kind == "step" and event.snapshot.seed_of == (2, len(s._doc.grid)) and "cancel" not in kinds:
            s.cancel()

    remove = s.add_listener(cancel_in_the_second_window)
    s.refine()
    s.wait()
    remove()
    n = len(s._doc.grid)
    assert "cancel" in kinds and not s.busy and s.snapshot().error is None
    assert len(s.snapshot().labels) == 2 and s.snapshot().labels[1].startswith(f"refine take (1 of {n} windows")
    assert s.snapshot().labels[1].endswith("cancelled)")
    part = s.motion.joints.copy()
    w = s._doc.grid[0]
    assert not np.array_equal(part, source)
    assert np.array_equal(part[s._doc.grid20.to_native(w[1]) + 1:], source[s._doc.grid20.to_native(w[1]) + 1:])
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, source)
    s.refine()  # a new refine after the cancel runs to the end
    s.wait()
    last = s.snapshot().labels[-1]
    assert last.startswith(f"refine take ({n} windows") and "cancelled" not in last


def test_a_take_refine_asks_for_one_seed(take_session):
    take_session.refine(count=3)
    with pytest.raises(EditError, match="set Seeds to 1"):
        take_session.wait()
    assert take_session.snapshot().labels[1:] == ()


def test_a_take_project_keeps_the_refine_as_one_step(take_session, tiny_prior, tmp_path):
    s = take_session
    source = s.motion.joints.copy()
    s.refine()
    s.save(tmp_path / "take.dno")
    s.wait()
    with Session.open(tmp_path / "take.dno", tiny_prior, autosave=False, threads=1) as r:
        r.wait()
        assert np.array_equal(r.motion.joints, s.motion.joints) and r.snapshot().labels == s.snapshot().labels
        r.undo()
        r.wait()
        assert np.array_equal(r.motion.joints, source)


def test_a_version_1_order_names_one_window_per_edit():
    assert _indices(3) == (3,) and _indices([0, 1, 2]) == (0, 1, 2)


def test_a_frame_range_refines_only_the_windows_that_reach_it(take_session):
    s = take_session
    source = s.motion.joints.copy()
    doc = s._doc
    first, last = 10, 20  # native frames inside the first window only
    s.refine(frames=(first, last))
    s.wait()
    reached = [k for k, (a, b) in enumerate(doc.grid) if a <= doc.grid20.to20(last) and doc.grid20.to20(first) < b]
    assert sorted(doc.windows) == reached and s.snapshot().labels[1].startswith(f"refine take ({len(reached)} window")
    beyond = doc.grid20.to_native(max(doc.grid[k][1] for k in reached)) + 1
    assert np.array_equal(s.motion.joints[beyond:], source[beyond:])  # frames no refined window reaches: bit-exact
    with pytest.raises(EditError, match="the take has frames"):
        s.refine(frames=(0, s.motion.frames))
        s.wait()


def test_a_clip_is_refined_whole(tiny_session):
    s = tiny_session()
    with pytest.raises(EditError, match="long take"):
        s.refine(frames=(0, 10))
