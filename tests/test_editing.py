"""editing units: constraints, the bounded history, atomic writes, the project file, BVH export round trip."""

from __future__ import annotations

import os
import zipfile

import numpy as np
import pytest
import torch

from dno.motion.bvh import read_bvh
from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.motion.skeleton import NUM_JOINTS
from dno.optim.criteria import JointTarget, Obstacles
from editing import constraints as cons
from editing import files
from editing.history import Entry, History
from editing.motion import EditError, Motion, Settings, joint_index
from tests import synth

F = 16


def _entry(i: int, frames: int = F) -> Entry:
    z = np.full((frames, 263), float(i), np.float32)
    return Entry(z, (cons.drag(21, 3, (0.1, 1.0, float(i))),), Settings(), f"e{i}", seed=i, serial=i)


def test_joint_names_and_frames_are_checked_with_clear_messages():
    assert joint_index("right_wrist") == 21 and joint_index(0) == 0
    with pytest.raises(EditError, match="unknown joint 'nose'.*right_wrist"):
        joint_index("nose")
    with pytest.raises(EditError, match="outside 0..21"):
        joint_index(22)
    with pytest.raises(EditError, match="frame 16 is outside the motion .0..15."):
        cons.check_frame(16, F)
    with pytest.raises(EditError, match="must be finite"):
        cons.drag(21, 3, (np.nan, 0.0, 0.0))
    with pytest.raises(EditError, match="refers to frame 20"):
        cons.drag(21, 20, (0.0, 1.0, 0.0)).criterion(F)


def test_constraints_build_their_criteria_and_round_trip_through_json():
    joints = synth.motion(F, 0)
    made = [cons.drag(21, 5, (0.3, 1.2, 0.1), hold=(4, 6)), cons.pin(10, (0, 3), joints),
            cons.root_path([2, 9], [(0.0, 0.1), (0.2, 0.5)]), cons.obstacle(3, (0.5, 0.5), 0.25),
            cons.keyframe(7, joints[7])]
    for c in made:
        back = cons.Constraint.from_json(c.to_json())
        assert back == c and hash(back) == hash(c)
        crit = c.criterion(F)
        assert crit.loss(torch.tensor(joints[None]), None).shape == (1,)
    drag = made[0].criterion(F)
    assert isinstance(drag, JointTarget) and drag.mask[:, 21].sum() == 9  # 3 held frames x 3 axes
    assert made[1].criterion(F).loss(torch.tensor(joints[None]), None).item() < 1e-10
    assert isinstance(made[3].stop_criterion(F), Obstacles) and made[3].stop_criterion(F).weight == 1.0
    assert made[0].edited_frames(joints) == [4, 5, 6]


def test_history_undo_redo_and_a_new_push_drops_the_redo_branch():
    h = History()
    assert h.current is None and not h.can_undo and not h.can_redo
    for i in range(3):
        h.push(_entry(i))
    assert h.undo().label == "e1" and h.undo().label == "e0" and h.undo() is None
    assert h.redo().label == "e1"
    h.push(_entry(9))
    assert h.labels() == ["e0", "e1", "e9"] and not h.can_redo and h.index == 2


def test_history_is_bounded_by_bytes_dropping_the_oldest_but_never_the_current():
    one = _entry(0).nbytes
    h = History(limit_bytes=3 * one)
    for i in range(6):
        h.push(_entry(i))
    assert h.labels() == ["e3", "e4", "e5"] and h.index == 2 and h.dropped == 3
    h.undo(), h.undo()  # current is the oldest now
    h.limit_bytes = 2 * one
    h.push(_entry(7))  # drops e4 (the redo branch goes first), keeps the current e3
    assert h.labels() == ["e3", "e7"] and h.current.label == "e7"
    tiny = History(limit_bytes=1)
    tiny.push(_entry(1))
    assert tiny.labels() == ["e1"]  # the current entry stays even above the limit


def test_entries_are_immutable():
    e = _entry(1)
    with pytest.raises(ValueError):
        e.z[0, 0] = 5.0
    m = Motion(synth.motion(F, 0), np.zeros((F, 263)))
    with pytest.raises(ValueError):
        m.joints[0, 0, 0] = 1.0


def test_write_atomic_leaves_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    target = tmp_path / "p.dno"
    files.save_project(target, [_entry(0)], 0, "abc")
    before = target.read_bytes()
    renames = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (renames.append((a, b)), real_replace(a, b)))

    def broken(tmp):
        tmp.write_bytes(b"half a file")
        raise OSError("disk full")

    with pytest.raises(EditError, match="disk full"):
        files.write_atomic(target, broken)
    assert target.read_bytes() == before and not renames  # never renamed over the target
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.dno"]  # no temporary left behind
    files.save_project(target, [_entry(0), _entry(1)], 1, "abc")
    (tmp, dst), = renames
    assert str(dst) == str(target) and os.path.dirname(tmp) == str(tmp_path) and tmp != str(target)


def test_project_round_trip_and_damaged_projects(tmp_path):
    entries = [_entry(0), _entry(1, frames=20)]
    path = files.save_project(tmp_path / "p.dno", entries, 1, "prior-x", {"pid": 1})
    proj = files.load_project(path)
    assert proj.index == 1 and proj.prior_id == "prior-x" and proj.meta["pid"] == 1
    for a, b in zip(proj.entries, entries, strict=True):
        assert a.same_state(b) and a.label == b.label and a.seed == b.seed
    (tmp_path / "junk.dno").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(EditError, match="damaged or not a .dno file"):
        files.load_project(tmp_path / "junk.dno")
    with zipfile.ZipFile(tmp_path / "other.dno", "w") as zf:
        zf.writestr("project.json", '{"format": "something-else"}')
    with pytest.raises(EditError, match="not a DNO Studio project"):
        files.load_project(tmp_path / "other.dno")


def _wobbly(frames: int, offsets: np.ndarray) -> np.ndarray:
    """A motion whose bones change length from frame to frame by up to ±10 %, as decoded motions' do."""
    from dno.motion.skeleton import PARENTS, ik

    j = synth.motion(frames, 1)
    local = ik(j, offsets)
    scale = 1 + 0.1 * np.sin(np.arange(frames)[:, None] * 0.7 + np.arange(22)[None])  # (F, 22)
    glob, out = [local[:, 0]], [j[:, 0]]
    for k in range(1, 22):
        p = PARENTS[k]
        out.append(out[p] + np.einsum("fij,j->fi", glob[p], offsets[k]) * scale[:, k : k + 1])
        glob.append(glob[p] @ local[:, k])
    return np.stack(out, axis=1).astype(np.float32)


@pytest.mark.parametrize("exact", [True, False])
def test_exported_bvh_reimports_to_the_same_joints_within_1cm(tmp_path, exact):
    offsets = synth.offsets()
    joints = _wobbly(40, offsets) if exact else synth.on_skeleton(40, offsets)  # a classic rig needs true bones
    motion = Motion(joints, np.zeros((40, 263)))
    path = files.export_bvh(tmp_path / "out.bvh", motion, offsets, exact=exact)
    raw = read_bvh(path)
    order = [raw.names.index(n) for n in cons.JOINT_NAMES]
    positions = raw.global_positions()[:, order]  # what Blender shows: file units are metres
    assert np.abs(positions - joints).max() < 0.01
    back = files.read_motion(path, offsets, 196)  # the session's import: floor at 0, frame 0 canonical
    expected = canonicalize(joints, sigma=HEADING_SIGMA)
    assert back.shape == joints.shape and np.linalg.norm(back - expected, axis=-1).max() < 0.01
    cm = files.export_bvh(tmp_path / "out_cm.bvh.gz", motion, offsets, unit="cm", exact=exact)
    assert np.abs(read_bvh(cm).global_positions()[:, order] / 100.0 - joints).max() < 0.01


def test_a_classic_rig_export_of_wobbly_bones_is_off_which_is_why_exact_is_the_default(tmp_path):
    offsets = synth.offsets()
    joints = _wobbly(40, offsets)
    path = files.export_bvh(tmp_path / "rig.bvh", Motion(joints, np.zeros((40, 263))), offsets, exact=False)
    raw = read_bvh(path)
    order = [raw.names.index(n) for n in cons.JOINT_NAMES]
    assert np.abs(raw.global_positions()[:, order] - joints).max() > 0.02


def test_read_motion_accepts_features_and_joints_npy(tmp_path):
    offsets = synth.offsets()
    joints = synth.on_skeleton(30, offsets)
    np.save(tmp_path / "j.npy", joints)
    from dno.motion.representation import joints_to_features

    np.save(tmp_path / "f.npy", joints_to_features(joints, offsets))
    a = files.read_motion(tmp_path / "j.npy", offsets, 196)
    b = files.read_motion(tmp_path / "f.npy", offsets, 196)
    assert a.shape == b.shape == (30, NUM_JOINTS, 3) and np.abs(a - b).max() < 1e-3
    assert files.read_motion(tmp_path / "j.npy", offsets, 196, start=5, frames=10).shape == (10, NUM_JOINTS, 3)
    with pytest.raises(EditError, match="at most 20; import a part"):
        files.read_motion(tmp_path / "j.npy", offsets, 20)
    np.save(tmp_path / "cm.npy", joints * 100)
    with pytest.raises(EditError, match="centimetres"):
        files.read_motion(tmp_path / "cm.npy", offsets, 196)


def test_a_windowed_run_changes_only_the_latent_frames_near_the_edit(tiny_prior):
    from dno.optim.run import Run
    from editing.motion import EditConfig
    from editing.problems import decode, plan_edit

    prior = tiny_prior
    settings = Settings(ddim_steps=2, edit=EditConfig(window=3, tol_cm=0.0, max_steps=4))
    z = np.random.default_rng(0).normal(size=(F, 263)).astype(np.float32)
    motion = decode(prior, z, settings)
    c = cons.drag(21, 8, tuple(motion.joints[8, 21] + 0.2))
    run = Run(prior, settings.decoding, z, plan_edit(settings, motion, z, (c,), c).problem)
    for _ in range(4):
        run.step()
    moved = np.abs(run.dno.z[0].numpy() - z).max(axis=1) > 0
    assert moved[5:12].all() and not moved[:5].any() and not moved[12:].any()


def test_a_constraint_weight_scales_its_criterion_but_not_its_stop_and_round_trips():
    joints = torch.tensor(synth.motion(F, 0)[None])
    for c in (cons.drag(21, 5, (0.3, 1.2, 0.1)), cons.root_path([2, 9], [(0.0, 0.1), (0.2, 0.5)]),
              cons.obstacle(1, (0.0, 0.0), 0.5)):
        heavy = c.with_weight(2.5)
        plain = float(c.criterion(F).loss(joints, None))
        assert plain > 0
        assert float(heavy.criterion(F).loss(joints, None)) == pytest.approx(2.5 * plain, rel=1e-6)
        assert float(heavy.stop_criterion(F).loss(joints, None)) == pytest.approx(
            float(c.stop_criterion(F).loss(joints, None)), rel=1e-6)
        back = cons.Constraint.from_json(heavy.to_json())
        assert back == heavy and back.weight == 2.5
    old_record = {"id": "path", "kind": "path", "params": {"frames": [2], "points": [[0.0, 0.1]]}}
    assert cons.Constraint.from_json(old_record).weight == 1.0  # files written before weights existed
    for bad in (0, -1.0, float("nan"), float("inf"), 1e3, "2", True):
        with pytest.raises(EditError, match="weight"):
            cons.drag(21, 5, (0.3, 1.2, 0.1)).with_weight(bad)
