"""Held-out evaluation: the data helpers read every take the project reads (Bandai and CMU BVH, HDM05
ASF/AMC) onto the canonical skeleton, and `bench.prior --eval` / `dno.evaluation.evaluate --eval`
score against every take of another folder, normalised by the training windows. Real files from
../shared/mocap (skipped where they are missing)."""

from __future__ import annotations

from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from bench.prior import load_real
from dno.evaluation import metrics
from dno.evaluation.evaluate import fid_reference
from dno.motion.retarget import load_motion
from dno.motion.skeleton import JOINT_NAMES, Skeleton, to_canonical
from dno.prior.data import list_held_out, list_takes, on_the_floor, split_files, take_motion, windows_from_files

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
BANDAI = [p for kind in ("walk", "run") for p in sorted((MOCAP / "bandai").glob(f"dataset-1_{kind}_*.bvh.gz"))[:8]]
HDM = MOCAP / "hdm05"
pytestmark = pytest.mark.skipif(not (BANDAI and HDM.exists() and (MOCAP / "cmu").exists()),
                                reason="../shared/mocap is missing")


def test_a_bandai_take_reads_as_the_bvh_pipeline_reads_it():
    np.testing.assert_allclose(take_motion(BANDAI[0]), load_motion(BANDAI[0], canonical=False), atol=1e-5)


def test_hdm05_takes_are_listed_and_reach_the_canonical_skeleton():
    takes = list_takes(HDM)
    assert len(takes) > 200 and all(p.name.endswith(".amc.gz") for p in takes)
    joints = take_motion(HDM / "HDM_bd_lieDownFloor_002_120.amc.gz")  # its collars sit on the spine in the ASF
    collars = [JOINT_NAMES.index("left_collar"), JOINT_NAMES.index("right_collar")]
    assert np.linalg.norm(joints[:, collars[0]] - joints[:, collars[1]], axis=-1).min() > 0.05
    assert np.isfinite(to_canonical(joints, Skeleton.load().offsets)).all()  # NaN with both collars on one point


def test_a_take_retargeted_onto_the_canonical_skeleton_stays_on_the_floor():
    offsets = Skeleton.load().offsets
    cmu = to_canonical(take_motion(MOCAP / "cmu" / "002_01.bvh.gz"), offsets)
    assert cmu[..., 1].min() > 0.05  # the actor's legs are longer than the canonical skeleton's
    assert on_the_floor(cmu)[..., 1].min() == pytest.approx(0.0, abs=1e-6)
    bandai = to_canonical(take_motion(BANDAI[0]), offsets)
    assert on_the_floor(bandai) is bandai  # within a centimetre: left bit for bit


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A training folder of 8 Bandai walks and 8 runs and a held-out folder of 3 CMU and 2 HDM05 takes (links)."""
    root = tmp_path_factory.mktemp("held_out")
    train, held = root / "bandai", root / "unseen"
    train.mkdir()
    held.mkdir()
    for p in BANDAI:
        (train / p.name).symlink_to(p)
    unseen = sorted((MOCAP / "cmu").glob("0*.bvh.gz"))[:3] + [HDM / "HDM_bd.asf.gz",
                                                                HDM / "HDM_bd_lieDownFloor_002_120.amc.gz",
                                                                HDM / "HDM_bd_lieDownFloor_001_120.amc.gz"]
    for p in unseen:
        (held / p.name).symlink_to(p)
    return train, held


def test_bench_prior_eval_scores_every_held_out_take_against_the_training_split(folders):
    train, held = folders
    split = load_real(train, 24, 20)
    unseen = load_real(train, 24, 20, [held])
    np.testing.assert_array_equal(unseen.train, split.train)  # the training windows (and normalisation) stay
    takes = list_held_out([held])
    assert len(takes) == 5 and len(unseen.val) == len(windows_from_files(takes, 24, 20)) > len(split.val)
    assert np.isfinite(unseen.val).all()


def test_evaluate_eval_measures_fid_against_the_held_out_windows(folders):
    train, held = folders
    training = load_real(train, 24, 20).train
    plain = fid_reference(training, Namespace(eval=None, eval_takes=[], frames=24))
    unseen = fid_reference(training, Namespace(eval=[held], eval_takes=[], frames=24))
    assert plain.reference is plain.stats and unseen.stats is not unseen.reference
    windows = load_real(train, 24, 10, [held]).val
    assert unseen.fid_k(windows) == pytest.approx(0.0, abs=1e-6)  # the held-out windows against themselves
    assert plain.fid_k(windows) > 1.0
    assert unseen.fid_k(training) == pytest.approx(metrics.fid(metrics.kinetic_features(training),
                                                               metrics.kinetic_features(windows),
                                                               metrics.kinetic_features(training)))
    assert split_files(list_takes(train))["val"]  # the split the default protocol scores against


def test_extend_cache_adds_other_studios_takes_unlabelled_on_the_base_skeleton_minus_the_held_out(tmp_path):
    from dno.motion.representation import joints_to_features, mirror_joints
    from dno.prior.data import extend_cache, load_takes, write_cache

    offsets = Skeleton.load().offsets
    base = tmp_path / "base.npz"
    bandai = joints_to_features(on_the_floor(to_canonical(take_motion(BANDAI[0]), offsets)), offsets)
    write_cache(base, [bandai, bandai[:50]], [(True, 1, 2, "a.bvh"), (False, 1, 2, "b.bvh")], ["walk"], ["happy"],
                offsets)
    extra = tmp_path / "studio"
    extra.mkdir()
    picks = [MOCAP / "cmu" / "002_01.bvh.gz", HDM / "HDM_bd.asf.gz", HDM / "HDM_bd_lieDownFloor_002_120.amc.gz",
             HDM / "HDM_bd_depositFloorR_001_120.amc.gz"]
    for p in picks:
        (extra / p.name).symlink_to(p)
    out = tmp_path / "extended.npz"
    extend_cache([extra], ["HDM_bd_deposit*"], out, base=base, repeat=2)
    train, val = load_takes("train", out), load_takes("val", out)
    assert len(val.features) == 1 and len(train.features) == 1 + 2 * 2 * 2  # 2 takes, mirrored, twice each
    assert train.names[1:] == ["002_01.bvh.gz"] * 4 + ["HDM_bd_lieDownFloor_002_120.amc.gz"] * 4
    assert (train.content[1:] == 0).all() and (train.style[1:] == 0).all() and train.content[0] == 1
    np.testing.assert_array_equal(train.offsets, offsets)
    joints = on_the_floor(to_canonical(take_motion(picks[0]), offsets))
    np.testing.assert_allclose(train.features[1], joints_to_features(joints, offsets), atol=1e-6)
    np.testing.assert_allclose(train.features[3], joints_to_features(mirror_joints(joints), offsets), atol=1e-6)


def test_a_held_out_set_can_be_some_people_of_a_folder():
    tr = list_held_out([HDM, MOCAP / "cmu"], ["HDM_tr_*", "007_*"])
    everyone = list_held_out([HDM, MOCAP / "cmu"])
    assert tr and set(tr) < set(everyone)
    assert all(p.name.startswith(("HDM_tr_", "007_")) for p in tr)
    assert len(tr) == sum(p.name.startswith(("HDM_tr_", "007_")) for p in everyone)
    with pytest.raises(FileNotFoundError, match="matches nobody_"):
        list_held_out([HDM], ["nobody_*"])


def test_extend_cache_can_give_the_extra_takes_labels_of_their_own(tmp_path):
    from dno.motion.representation import joints_to_features
    from dno.prior.data import extend_cache, load_takes, write_cache

    offsets = Skeleton.load().offsets
    base = tmp_path / "base.npz"
    bandai = joints_to_features(on_the_floor(to_canonical(take_motion(BANDAI[0]), offsets)), offsets)
    write_cache(base, [bandai], [(True, 1, 2, "a.bvh")], ["walk"], ["normal", "happy"], offsets)
    extra = tmp_path / "studio"
    extra.mkdir()
    (extra / "002_01.bvh.gz").symlink_to(MOCAP / "cmu" / "002_01.bvh.gz")
    out = tmp_path / "labelled.npz"
    extend_cache([extra], [], out, base=base, label="other-studio")
    train = load_takes("train", out)
    assert train.content_names == ["walk", "other-studio"] and train.style_names == ["normal", "happy", "other-studio"]
    assert list(train.content) == [1, 2, 2] and list(train.style) == [2, 3, 3]  # style 0 would train the dropped token
    with pytest.raises(ValueError, match="already one of the base's labels"):
        extend_cache([extra], [], tmp_path / "again.npz", base=base, label="walk")
