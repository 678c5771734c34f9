"""A drag keeps the joints the other drags and pins hold (dno.motion.reach.Held): a wrist dragged beyond
its reach leans the upper body, and a wrist dragged a few frames before stays at its target, on a clip,
on a take's session and in the take's export."""

from __future__ import annotations

import numpy as np

from dno.motion import reach
from dno.motion.skeleton import JOINT_NAMES
from dno.motion.take import read_take, take_joints
from editing import EditConfig, Session, Settings

RIGHT, LEFT = JOINT_NAMES.index("right_wrist"), JOINT_NAMES.index("left_wrist")
KEPT_M = 0.005  # both wrists after the second drag
EXPORTED_M = 0.01  # in the take's export: the re-aim onto the rig's bone lengths adds a few mm (test_take_frames)


def _leaning_target(joints: np.ndarray, frame: int, beyond: float) -> np.ndarray:
    """(3,) a left-wrist target `beyond` m past the straight arm's reach, along shoulder → wrist at frame."""
    lb = reach.limb(LEFT)
    shoulder, wrist = joints[frame, lb.root], joints[frame, LEFT]
    length = reach.reach_length(joints[frame:frame + 1], lb)[0]
    return shoulder + (wrist - shoulder) / np.linalg.norm(wrist - shoulder) * (length + beyond)


def _off(joints: np.ndarray, frame: int, joint: int, to) -> float:
    return float(np.linalg.norm(joints[frame, joint] - np.asarray(to)))


def test_a_lean_puts_a_wrist_held_nearby_back_and_leans_less_when_it_cannot_reach(synth_walk):
    held_frame, frame = 26, 30
    held = (reach.Held(RIGHT, held_frame, held_frame, synth_walk[held_frame, RIGHT][None].astype(np.float64)),)
    for beyond in (0.1, 0.9):  # a lean the other arm can follow, and one that takes its shoulder out of reach
        far = _leaning_target(synth_walk, frame, beyond)
        alone = reach.local_drag(synth_walk, None, LEFT, frame, frame, far)
        kept = reach.local_drag(synth_walk, None, LEFT, frame, frame, far, held=held)
        assert _off(alone.joints, held_frame, RIGHT, synth_walk[held_frame, RIGHT]) > 0.02  # the lean moved it
        assert _off(kept.joints, held_frame, RIGHT, synth_walk[held_frame, RIGHT]) < 1e-4
        assert _off(kept.joints, frame, LEFT, kept.target) < 1e-4
        lower = [0, 1, 2, 4, 5, 7, 8, 10, 11]
        assert np.array_equal(kept.joints[:, lower], alone.joints[:, lower])
    assert np.array_equal(reach.local_drag(synth_walk, None, LEFT, frame, frame, far, held=()).joints, alone.joints)


def _two_drags(s: Session, first: int, second: int) -> tuple[np.ndarray, np.ndarray]:
    """Drag the right wrist at `first` a little, then the left wrist at `second` past its reach (a lean);
    the two targets as the session holds them."""
    joints = s.motion.joints
    right = joints[first, RIGHT] + np.array([0.05, 0.04, -0.03])
    left = _leaning_target(joints, second, 0.15)
    for joint, frame, to in (("right_wrist", first, right), ("left_wrist", second, left)):
        s.grab(joint, frame)
        s.drag(joint, frame, tuple(float(v) for v in to))
        s.release(joint, frame)
        s.wait(timeout=120)
    targets = {c.get("joint"): np.asarray(c.get("to")) for c in s.snapshot().constraints if c.kind == "drag"}
    return targets[RIGHT], targets[LEFT]


def test_a_clips_second_drag_keeps_the_first_at_its_target(tiny_session):
    s = tiny_session()
    s.generate(seed=3, frames=40)
    s.wait()
    right, left = _two_drags(s, 18, 21)
    assert _off(s.motion.joints, 18, RIGHT, right) < KEPT_M
    assert _off(s.motion.joints, 21, LEFT, left) < KEPT_M


def test_a_takes_second_drag_keeps_the_first_in_the_session_and_the_export(tiny_prior, bandai_take, tmp_path):
    edit = EditConfig(max_steps=3, tol_cm=0.0, fit_steps=3)
    with Session.open(bandai_take, tiny_prior, settings=Settings(ddim_steps=2, edit=edit), autosave=False) as s:
        first = s.motion.frames // 2
        second = first + int(round(4 * s._doc.ratio))  # four 20 fps frames later, within the lean's ramp
        right, left = _two_drags(s, first, second)
        assert _off(s.motion.joints, first, RIGHT, right) < KEPT_M
        assert _off(s.motion.joints, second, LEFT, left) < KEPT_M
        s.export_bvh(tmp_path / "out.bvh")
        s.wait()
        exported = take_joints(read_take(tmp_path / "out.bvh"), s.rig.fps)
        assert _off(exported, first, RIGHT, right) < EXPORTED_M
        assert _off(exported, second, LEFT, left) < EXPORTED_M
