"""In-between and blend end with a motion warp (dno.motion.warp, editing.problems.warp_keys / warp_seam):
exact keys and targets on the motion the editor shows, one history entry, undo exact; on the tiny prior."""

from __future__ import annotations

import numpy as np
import pytest

from dno.motion.warp import ease, key_offsets, seam_offsets
from dno.optim.tasks import align_after
from tests import synth

F = 16


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    return synth.motion(40, 1).astype(np.float32)


def test_key_offsets_meet_the_keys_and_leave_frames_beyond_the_ramp(walk):
    poses = walk[[0, 39]] + np.array([0.1, 0.02, -0.05], np.float32)
    offsets = key_offsets(walk, [0, 39], poses, ramp=12)
    assert np.allclose((walk + offsets)[[0, 39]], poses, atol=1e-6)
    assert not offsets[12:28].any()  # more than `ramp` frames from both keys: the motion's own
    steps = np.linalg.norm(np.diff(offsets, axis=0), axis=-1).max()
    assert steps < 0.02  # 11.6 cm (|0.1, 0.02, -0.05|) spread over the ramp, no jump
    assert ease(0.0) == 1.0 and ease(1.0) == 0.0 and ease(0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="one pose per key"):
        key_offsets(walk, [0, 40], poses)


def test_key_offsets_hold_a_planted_foot_over_the_floor_and_still_meet_the_keys(walk):
    planted = np.zeros((40, 2), bool)
    planted[5:15, 0] = True  # the left foot (ankle 7, toe 10) stands on frames 5..14
    poses = walk[[0, 39]] + np.array([0.1, 0.0, 0.1], np.float32)
    offsets = key_offsets(walk, [0, 39], poses, ramp=30, planted=planted)
    assert np.allclose((walk + offsets)[[0, 39]], poses, atol=1e-6)
    ground = offsets[5:15][:, [7, 10]][..., [0, 2]]
    assert np.abs(ground - ground[0]).max() < 1e-6  # the warp does not slide the planted foot
    plain = key_offsets(walk, [0, 39], poses, ramp=30)[5:15, 10, 0]
    assert plain.max() - plain.min() > 0.01  # ... where a warp blind to contacts moves it by 1.5 cm
    assert np.allclose(offsets[:, 11], key_offsets(walk, [0, 39], poses, ramp=30)[:, 11])  # the other foot swings


def test_key_offsets_of_keys_closer_than_the_ramp_are_still_exact(walk):
    poses = walk[[10, 14]] + np.array([0.0, 0.1, 0.0], np.float32)
    assert np.allclose((walk + key_offsets(walk, [10, 14], poses, ramp=10))[[10, 14]], poses, atol=1e-5)


def test_seam_offsets_keep_the_target_outside_and_join_it_smoothly(walk):
    target = np.concatenate([walk[:20], walk[20:] + np.array([0.3, 0.0, 0.2], np.float32)])  # a hard cut
    result = walk + np.array([0.0, 0.0, 0.05], np.float32) * np.arange(40)[:, None, None] / 40  # drifting
    offsets = seam_offsets(result, target, 15, 25)
    blended = result + offsets
    assert np.allclose(blended[:15], target[:15], atol=1e-6) and np.allclose(blended[25:], target[25:], atol=1e-6)
    added = np.linalg.norm(np.diff(offsets, axis=0), axis=-1).max(axis=-1)  # (39,) what the warp adds per frame
    assert added[14:25].max() < 0.07  # the 36 cm cut spread over the transition, at most ~1.5x its mean
    assert added[13] < 0.01 and added[25] < 0.01  # ... and joined at the slope of either side (the drift, 1.25 mm)
    with pytest.raises(ValueError, match="at least one side"):
        seam_offsets(result, target, 0, 40)


def _keys_cm(joints: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    """The worse key's RMS error (cm) of joints (F, 22, 3) at its first and last frames."""
    return max(float(np.sqrt(np.mean(np.sum((joints[k] - p) ** 2, -1)))) * 100 for k, p in ((0, start), (-1, end)))


def test_an_inbetween_shows_its_keys_exactly_as_one_entry_and_undoes_exactly(tiny_session):
    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.wait()
    before = s.motion.joints.copy()
    start, end = before[0], before[-1] + np.array([0.15, 0.0, 0.1], np.float32)
    shown_while_running = []
    s.add_listener(lambda e: shown_while_running.append(e.snapshot.preview.joints) if e.kind == "step"
                   and e.snapshot.last_step is not None else None)
    s.inbetween(start, end, seed=1)
    s.wait()
    assert len(shown_while_running) == tiny_session.RUN_STEPS  # each step's result, warped as it will commit
    assert max(_keys_cm(j, start, end) for j in shown_while_running) < 0.01
    entry = s.history.current
    assert len(s.history.entries) == 2 and entry.settings.detail is not None
    assert _keys_cm(s.motion.joints, start, end) < 0.01  # the keys on the motion shown, not the run's ~cm
    assert entry.info["objective_cm"] < 0.01 and entry.info["run_objective_cm"] > 0.5 and entry.info["warp_cm"] > 0
    shown = s.motion.joints.copy()
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, before)
    s.redo()
    s.wait()
    assert np.array_equal(s.motion.joints, shown)


def test_a_task_out_of_time_ends_on_its_best_step_and_still_meets_its_keys(tiny_session):
    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.configure(task_warp_steps=50, task_warp_s=1e-9)  # every step ends after the time budget
    s.wait()
    start, end = s.motion.joints[0], s.motion.joints[-1] + np.array([0.1, 0.0, 0.0], np.float32)
    s.inbetween(start, end, seed=2)
    s.wait()
    info = s.history.current.info
    assert info["reason"] == "time" and info["steps"] == 1 and _keys_cm(s.motion.joints, start, end) < 0.01


def test_an_inbetween_for_two_seeds_keeps_each_alternatives_warp(tiny_session):
    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.wait()
    start, end = s.motion.joints[0], s.motion.joints[-1] + np.array([0.0, 0.0, 0.2], np.float32)
    s.inbetween(start, end, seed=5, count=2)
    s.wait()
    entry = s.history.current
    assert len(s.history.entries) == 2 and len(entry.alternatives) == 2
    a, b = entry.alternatives
    assert a.detail is not None and b.detail is not None and a.detail != b.detail
    last = s.motion.joints.copy()
    s.choose(0)
    s.wait()
    assert len(s.history.entries) == 2 and s.history.current.settings.detail == a.detail
    assert _keys_cm(s.motion.joints, start, end) < 0.01 and not np.array_equal(s.motion.joints, last)


def test_a_blend_keeps_both_inputs_outside_its_transition(tiny_session):
    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.wait()
    first = s.motion.joints.copy()
    other = synth.motion(12, 2).astype(np.float32)
    s.blend(other, window=4, seed=1)
    s.wait()
    shown, placed = s.motion.joints, align_after(first[None], other[None])[0]
    lo, hi = F - 2, F + 2  # dno.optim.tasks.blend's transition of 4 frames around the seam
    assert shown.shape == (F + 12, 22, 3) and len(s.history.entries) == 2
    assert np.allclose(shown[:lo], first[:lo], atol=1e-5) and np.allclose(shown[hi:], placed[hi - F:], atol=1e-5)
    assert np.linalg.norm(np.diff(shown[lo - 1:hi + 1], axis=0), axis=-1).max() < 0.25  # joined, no jump
    s.undo()
    s.wait()
    assert np.array_equal(s.motion.joints, first)


def test_the_tasks_panels_inbetween_for_two_seeds_lands_as_one_entry_the_history_panel_offers(studio_of):
    """The Tasks panel's in-between (the call its button makes) for 2 seeds, headless: one entry, its keys
    (the motion's own first and last poses) met on what the viewport shows, alternative 0 picked in History."""
    from app import events as ev
    from app.panels import tasks

    hs = studio_of(frames=F)
    start, end = hs.state.snap.motion.joints[[0, -1]]
    f = tasks.form(hs.state)
    f.count, f.seed = 2, 4
    tasks._run(hs.state, f, "in-between", lambda seed, n: hs.state.session.inbetween(seed=seed, count=n))
    hs.settle()
    hs.play([], then=2)
    snap = hs.state.snap
    assert len(snap.labels) == 2 and len(snap.alternatives) == 2 and snap.chosen == 1
    assert _keys_cm(snap.motion.joints, start, end) < 0.01
    x0, y0, x1, y1 = hs.state.rects["history alternative 0"]
    hs.play(ev.click(x0 + 8, (y0 + y1) / 2))
    hs.settle()
    snap = hs.state.snap
    assert snap.chosen == 0 and len(snap.labels) == 2 and _keys_cm(snap.motion.joints, start, end) < 0.01


def test_a_warped_alternative_saves_and_reopens_as_shown(tiny_session, tmp_path):
    from editing import Session

    s = tiny_session()
    s.generate(seed=3, frames=F)
    s.wait()
    start, end = s.motion.joints[0], s.motion.joints[-1] + np.array([0.1, 0.0, 0.0], np.float32)
    s.inbetween(start, end, seed=5, count=2)
    s.choose(0)
    s.save(tmp_path / "warped")
    s.wait()
    reopened = Session.open(tmp_path / "warped.dno", s.prior, threads=1, autosave=False)
    reopened.wait()
    try:
        assert np.array_equal(reopened.motion.joints, s.motion.joints)
        assert _keys_cm(reopened.motion.joints, start, end) < 0.01  # the chosen seed's warp, not the last's
    finally:
        reopened.close()


def test_an_inbetween_of_another_length_starts_warm_from_the_motion_retimed(tiny_prior):
    """The current latent and its detail, resampled to the new length, decode near the keys (the motion's
    own first and last poses), so the run starts there instead of from noise."""
    from editing import Settings
    from editing.problems import decode, inbetween_start, random_latent, resampled, stretch, with_detail

    joints, z = synth.motion(F, 1).astype(np.float32), random_latent(F, 3)
    settings = with_detail(tiny_prior, z, Settings(), joints)  # as an import leaves it: the motion shown exactly
    assert stretch(F, 24)[[0, -1]].tolist() == [0, F - 1] and np.all(np.diff(stretch(F, 24)) >= 0)
    assert resampled(settings, 24).detail.frames == 24 and resampled(settings, F) is settings
    z0, warm = inbetween_start(tiny_prior, settings, z, joints[0], joints[-1], 24, seed=1)
    assert warm and z0.shape == (24, 263)
    assert np.allclose(z0[[0, -1]], z[[0, -1]])  # the seed's noise only away from the keys
    keys = np.stack([joints[0], joints[-1]])
    warm_cm = np.linalg.norm(decode(tiny_prior, z0, resampled(settings, 24)).joints[[0, -1]] - keys, axis=-1).mean()
    noise_cm = np.linalg.norm(decode(tiny_prior, random_latent(24, 1), Settings()).joints[[0, -1]] - keys,
                              axis=-1).mean()
    assert warm_cm < noise_cm


def test_a_blend_starts_its_appended_frames_from_the_other_motions_latent():
    from editing.problems import blend_start, random_latent

    current, appended = random_latent(F, 3), random_latent(12, 4)
    z0, warm = blend_start(current, appended, seed=1)
    assert not warm and z0.shape == (F + 12, 263) and np.array_equal(z0[:F], current)
    assert np.corrcoef(z0[F:].ravel(), appended.ravel())[0, 1] > 0.9  # the other's latent, the seed's noise mixed in
    assert not np.allclose(blend_start(current, appended, seed=2)[0][F:], z0[F:])  # seeds still differ
