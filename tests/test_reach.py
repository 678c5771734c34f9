"""Kinematic drags (dno.motion.reach): the joint reaches its target, the rest of the body stays,
bones keep their lengths, and an unreachable target is projected onto the limb's reach."""

import numpy as np
import pytest

from dno.motion.reach import descendants, falloff, limb, local_drag, reach_length
from dno.motion.skeleton import JOINT_NAMES, PARENTS

WRIST, ANKLE, TOE, HEAD = (JOINT_NAMES.index(n) for n in ("right_wrist", "left_ankle", "left_foot", "head"))
LOWER = [0, 1, 2, 4, 5, 7, 8, 10, 11]  # the pelvis, legs and feet


def _bones(joints: np.ndarray) -> np.ndarray:
    return np.stack([np.linalg.norm(joints[:, j] - joints[:, p], axis=-1) for j, p in enumerate(PARENTS) if p >= 0], -1)


@pytest.mark.parametrize("joint", [WRIST, ANKLE, TOE, HEAD])
def test_the_joint_reaches_its_target_and_the_rest_stays(synth_walk, joint):
    frame = 30
    root = synth_walk[frame, limb(joint).root]
    target = synth_walk[frame, joint] + 0.3 * (root - synth_walk[frame, joint]) + np.array([0.05, 0.02, 0.06])
    drag = local_drag(synth_walk, None, joint, frame, frame, target, ramp=10, margin=20)
    reached = np.linalg.norm(drag.joints[frame, joint] - target)
    assert reached < (0.01 if joint != HEAD else 0.2)  # a head swings on its neck: only the direction is met
    moved = set(limb(joint).moved)
    others = [j for j in range(len(PARENTS)) if j not in moved]
    np.testing.assert_allclose(drag.joints[:, others], synth_walk[:, others], atol=1e-5)
    np.testing.assert_allclose(drag.joints[:9], synth_walk[:9], atol=1e-5)  # beyond the ramp: untouched
    np.testing.assert_allclose(_bones(drag.joints), _bones(synth_walk), atol=1e-4)
    assert not drag.projected or joint == HEAD


def test_a_target_out_of_reach_is_projected_onto_the_reach_sphere(synth_walk):
    frame, lb = 30, limb(WRIST)
    far = synth_walk[frame, WRIST] + np.array([2.0, 0.0, 0.0])
    drag = local_drag(synth_walk, None, WRIST, frame, frame, far)
    assert drag.projected
    root = drag.joints[frame, lb.root]  # the shoulder, carried by the upper body's lean
    length = reach_length(synth_walk, lb)[frame]
    assert np.linalg.norm(drag.target - root) == pytest.approx(0.995 * length, abs=2e-3)
    direction = (far - root) / np.linalg.norm(far - root)
    assert np.dot((drag.target - root) / np.linalg.norm(drag.target - root), direction) > 0.999
    leaned = np.linalg.norm(root - synth_walk[frame, lb.root])
    assert 0.1 < leaned < 0.6  # the body leans towards it, at most LEAN_MAX
    np.testing.assert_allclose(drag.joints[:, LOWER], synth_walk[:, LOWER], atol=1e-5)


def test_the_result_shapes_the_limb_but_not_the_body(synth_walk):
    """An optimiser's result that also moved the pelvis: the pose keeps the start's body."""
    frame = 30
    result = synth_walk + np.array([0.2, 0.0, 0.0], np.float32)  # the whole body shifted
    target = synth_walk[frame, WRIST] + np.array([0.0, 0.1, 0.0])
    drag = local_drag(synth_walk, result, WRIST, frame, frame, target)
    assert np.linalg.norm(drag.joints[frame, WRIST] - target) < 0.01
    assert np.abs(drag.joints[:, LOWER] - synth_walk[:, LOWER]).max() < 1e-5  # the body leans; the legs stay


def test_falloff_and_descendants():
    w = falloff(30, 10, 12, 4)
    assert w[10:13].tolist() == [1.0, 1.0, 1.0] and w[16] == 0.0 and w[5] == 0.0 and 0 < w[14] < 1
    assert descendants(JOINT_NAMES.index("right_shoulder")) == [JOINT_NAMES.index("right_elbow"), WRIST]


def test_within_reach_asks_only_the_held_frames_and_remembers_per_motion(synth_walk):
    """The reach of a drag depends only on its held frames (the answer on the whole motion is the answer
    on those frames alone), and a remembered answer is never given for another motion array."""
    from editing import constraints as cons
    from editing.drags import OUT_OF_REACH, within_reach

    frame = 30
    far = tuple(float(v) for v in synth_walk[frame, WRIST] + np.array([2.0, 0.0, 0.0]))
    c = cons.drag(WRIST, frame, far, (29, 31))
    whole = local_drag(synth_walk, None, WRIST, 29, 31, far, ramp=0, margin=0)
    elbow = synth_walk[frame, limb(WRIST).moved[0]]
    moved, note = within_reach(c, synth_walk)
    assert note == OUT_OF_REACH and np.array_equal(np.asarray(moved.get("to"), np.float32), whole.target)
    assert within_reach(c, synth_walk) == (moved, note)
    closer = synth_walk + (np.asarray(far) - elbow).astype(np.float32)  # the elbow at the target: within reach
    assert within_reach(c, closer) == (c, "")
