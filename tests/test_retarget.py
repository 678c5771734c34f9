"""Retargeting BVH skeletons to the 22 t2m joints (dno.motion.retarget)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dno.motion.bvh import read_bvh, write_bvh
from dno.motion.retarget import (
    BANDAI_MAP,
    CMU_MAP,
    UNITS,
    canonicalize,
    chain_length,
    detect_scale,
    detect_skeleton,
    load_motion,
    map_matrix,
    resample,
    retarget,
)
from dno.motion.skeleton import JOINT_NAMES, PARENTS, REST_DIRECTIONS, fk

BANDAI = Path(__file__).resolve().parents[1].parent / "shared" / "mocap" / "bandai"
LENGTHS = [0, .1, .1, .1, .4, .4, .12, .4, .4, .05, .12, .12, .2, .08, .08, .1, .1, .1, .26, .26, .25, .25]
REST = REST_DIRECTIONS * np.array(LENGTHS)[:, None]  # a T-pose facing +Z, left = +X, metres


def _ry(degrees: float) -> np.ndarray:
    return Rotation.from_euler("Y", degrees, degrees=True).as_matrix()


def _walk(frames: int, heading: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Root positions (F, 3) moving forward along `heading` and local rotations (F, 22, 3, 3)."""
    rots = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    rots[:, 0] = _ry(heading)
    rots[:, 1:] = Rotation.from_rotvec(rng.normal(0, 0.1, (frames * 21, 3))).as_matrix().reshape(frames, 21, 3, 3)
    forward = _ry(heading) @ [0, 0, 1.0]
    root = np.array([3.0, 0.95, -2.0]) + np.linspace(0, 1.5, frames)[:, None] * forward
    return root, rots


def _facing(joints: np.ndarray) -> np.ndarray:
    across = joints[2] - joints[1] + joints[17] - joints[16]
    f = np.cross([0, 1.0, 0], across)
    return f / np.linalg.norm(f)


def test_canonicalize_puts_floor_origin_and_facing_in_place() -> None:
    root, rots = _walk(10, heading=130.0, rng=np.random.default_rng(0))
    out = canonicalize(fk(rots, root, REST))
    assert out[..., 1].min() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(out[0, 0, [0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(_facing(out[0]), [0, 0, 1], atol=1e-12)
    assert out[0, 1, 0] > out[0, 2, 0]  # left hip at +X
    assert out[-1, 0, 2] > 1.0  # it walks forward along +Z


@settings(max_examples=30, deadline=None)
@given(yaw=st.floats(-180, 180), shift=st.tuples(*[st.floats(-50, 50)] * 3))
def test_canonicalize_ignores_where_the_motion_started(yaw: float, shift: tuple[float, float, float]) -> None:
    root, rots = _walk(5, heading=0.0, rng=np.random.default_rng(1))
    joints = fk(rots, root, REST)
    moved = joints @ _ry(yaw).T + np.array(shift)
    np.testing.assert_allclose(canonicalize(moved), canonicalize(joints), atol=1e-9)


def test_canonicalize_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(F, 22, 3\)"):
        canonicalize(np.zeros((4, 21, 3)))


def test_resample_is_linear_in_time() -> None:
    ramp = np.arange(31, dtype=float)[:, None, None] * np.ones((1, 2, 3))  # value = source frame index
    out = resample(ramp, 30.0000300, 20.0)  # a rounded "Frame Time: 0.0333333"
    assert out.shape == (21, 2, 3)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(21) * 1.5)
    np.testing.assert_array_equal(resample(ramp, 120.0, 20.0)[:, 1, 2], [0, 6, 12, 18, 24, 30])


def test_maps_build_interpolated_points() -> None:
    names = sorted({s for spec in BANDAI_MAP.values() for s, _ in ([(spec, 1)] if isinstance(spec, str) else spec)})
    w = map_matrix(names, BANDAI_MAP)
    assert w.shape == (22, len(names))
    spine3 = JOINT_NAMES.index("spine3")
    assert w[spine3, names.index("Chest")] == 0.5 and w[spine3, names.index("Neck")] == 0.5
    with pytest.raises(ValueError, match="do not sum to 1"):
        map_matrix(names, {**BANDAI_MAP, "head": (("Head", 0.6),)})
    with pytest.raises(ValueError, match="lacks the t2m joints \\['head'\\]"):
        map_matrix(names, {k: v for k, v in BANDAI_MAP.items() if k != "head"})


def test_detect_skeleton_names_the_known_maps_when_none_fits() -> None:
    assert detect_skeleton(["mixamorig:" + n for n in ["Hips", "Spine", "Chest", "Neck", "Head"]] + [
        f"{p}_{s}" for p in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "Toes")
        for s in "LR"]) == "bandai"
    with pytest.raises(ValueError, match=r"bandai \(missing .*cmu \(missing .*t2m .*joint_map="):
        detect_skeleton(["Root", "Pelvis", "Thigh"])


@pytest.mark.parametrize("unit", ["m", "cm"])
def test_centimetres_and_metres_give_the_same_motion(tmp_path, unit: str) -> None:
    root, rots = _walk(31, heading=-60.0, rng=np.random.default_rng(2))
    write_bvh(tmp_path / "m.bvh", JOINT_NAMES, PARENTS, REST, root, rots, 1 / 30, unit="m")
    write_bvh(tmp_path / f"x.{unit}.bvh", JOINT_NAMES, PARENTS, REST, root, rots, 1 / 30, unit=unit)
    ref = load_motion(tmp_path / "m.bvh", canonical=False)
    out = load_motion(tmp_path / f"x.{unit}.bvh", canonical=False)
    assert out.shape == (21, 22, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out, ref, atol=1e-5)
    forced = load_motion(tmp_path / f"x.{unit}.bvh", "t2m", scale=UNITS[unit] * 2, canonical=False)
    np.testing.assert_allclose(forced, 2 * ref, atol=1e-5)


def test_canonical_skeleton_takes_the_given_bone_lengths(tmp_path) -> None:
    root, rots = _walk(20, heading=45.0, rng=np.random.default_rng(3))
    write_bvh(tmp_path / "a.bvh", JOINT_NAMES, PARENTS, REST, root, rots, 1 / 20)
    longer = REST * 1.1
    out = load_motion(tmp_path / "a.bvh", offsets=longer)
    bones = np.linalg.norm(out[:, 1:] - out[:, list(PARENTS[1:])], axis=-1)
    np.testing.assert_allclose(bones, np.broadcast_to(np.linalg.norm(longer[1:], axis=-1), bones.shape), atol=1e-5)


CMU_SKELETON = [  # (name, parent, offset) in cgspeed units (0.0254 / 0.45 m); built for this test
    ("Hips", "", (0, 0, 0)), ("LowerBack", "Hips", (0, 0, 0)), ("Spine", "LowerBack", (0, 2.0, 0)),
    ("Spine1", "Spine", (0, 2.0, 0)), ("Neck", "Spine1", (0, 0, 0)), ("Neck1", "Neck", (0, 1.7, 0)),
    ("Head", "Neck1", (0, 1.7, 0)),
] + [row for side, sx, s in (("Left", 1, "L"), ("Right", -1, "R")) for row in [
    (f"{s}HipJoint", "Hips", (0, 0, 0)), (f"{side}UpLeg", f"{s}HipJoint", (1.6 * sx, -1.8, 0.6)),
    (f"{side}Leg", f"{side}UpLeg", (0, -7.4, 0)), (f"{side}Foot", f"{side}Leg", (0, -7.5, 0)),
    (f"{side}ToeBase", f"{side}Foot", (0, -0.6, 2.3)), (f"{side}Shoulder", "Spine1", (0, 0, 0)),
    (f"{side}Arm", f"{side}Shoulder", (3.3 * sx, 1.2, 0)), (f"{side}ForeArm", f"{side}Arm", (5.0 * sx, 0, 0)),
    (f"{side}Hand", f"{side}ForeArm", (3.5 * sx, 0, 0)), (f"{side}FingerBase", f"{side}Hand", (0.7 * sx, 0, 0)),
    (f"{side}HandIndex1", f"{side}FingerBase", (0.6 * sx, 0, 0)), (f"{s}Thumb", f"{side}Hand", (0.5 * sx, 0, 0.5)),
]]


def test_a_cmu_named_skeleton_retargets(tmp_path) -> None:
    names = [n for n, _, _ in CMU_SKELETON]
    parents = [names.index(p) if p else -1 for _, p, _ in CMU_SKELETON]
    offsets = np.array([o for _, _, o in CMU_SKELETON], dtype=float)
    assert len(names) == 31 and all(p < j for j, p in enumerate(parents))
    frames = 121
    rots = np.broadcast_to(np.eye(3), (frames, 31, 3, 3)).copy()
    rots[:, 0] = _ry(90.0)  # facing +X, walking along +X
    root = np.stack([np.linspace(0, 20, frames), np.full(frames, 17.0), np.zeros(frames)], axis=1)
    write_bvh(tmp_path / "cmu.bvh", names, parents, offsets, root, rots, 1 / 120)  # unit "m" writes values as given
    bvh = read_bvh(tmp_path / "cmu.bvh")
    assert detect_skeleton(bvh.names) == "cmu"
    joints = np.einsum("tj,fjc->ftc", map_matrix(bvh.names, CMU_MAP), bvh.global_positions())
    assert detect_scale(joints)[1] == "cmu"
    out = retarget(bvh, canonical=False)
    assert out.shape == (21, 22, 3)
    assert 1.1 < chain_length(out) < 1.5 and out[..., 1].min() == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(_facing(out[0]), [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(out[-1, 0] - out[0, 0], [0, 0, 20 * UNITS["cmu"]], atol=1e-5)


def test_implausible_sizes_ask_for_scale() -> None:
    joints = np.zeros((2, 22, 3))
    joints[:, :, 1] = np.arange(22) * 1e4
    with pytest.raises(ValueError, match="pass scale="):
        detect_scale(joints)


@pytest.fixture(scope="module")
def bandai_walk() -> Path:
    files = sorted(BANDAI.glob("dataset-1_walk_normal_*.bvh.gz"))
    if not files:
        pytest.skip(f"Bandai mocap not found at {BANDAI} (expected ../shared/mocap/bandai beside the repo)")
    return files[0]


def test_a_real_bandai_file_retargets_to_plausible_metres(bandai_walk: Path) -> None:
    bvh = read_bvh(bandai_walk)
    assert detect_skeleton(bvh.names) == "bandai" and all(len(c) == 6 for c in bvh.channels)
    out = load_motion(bandai_walk, canonical=False)
    assert out.dtype == np.float32 and out.shape[1:] == (22, 3)
    assert out.shape[0] == pytest.approx(bvh.num_frames * 20 / 30, abs=1)
    # The head joint sits at the base of the skull, ~0.15-0.25 m below the top: stature 1.5-1.9 m.
    assert 1.25 < out[0, 15, 1] < 1.7
    feet = out[:, [7, 8, 10, 11], 1]
    assert feet.min() == pytest.approx(0.0, abs=1e-6) and np.median(feet.min(1)) < 0.05
    np.testing.assert_allclose(out[0, 0, [0, 2]], 0.0, atol=1e-6)
    np.testing.assert_allclose(_facing(out[0]), [0, 0, 1], atol=1e-6)
    assert out[0, 1, 0] > out[0, 2, 0] and out[-1, 0, 2] > 0.5  # left at +X, walking towards +Z
