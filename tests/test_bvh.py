"""BVH reading, kinematics and writing (dno.motion.bvh)."""

from __future__ import annotations

import itertools
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dno.motion.bvh import Bvh, BvhError, euler_matrices, parse_bvh, read_bvh, write_bvh
from dno.motion.skeleton import JOINT_NAMES, PARENTS

# A hip with 6 channels, a knee with 3 (Z Y X) and an End Site. Line numbers matter below.
TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Knee
  {
    OFFSET 0 -1 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Foot
    {
      OFFSET 0 -1 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 0 0.5
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.05
1 2 3 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90 0 0 0
"""
FIRST_ROW_LINE = 24


def test_tiny_file_has_exact_forward_kinematics() -> None:
    bvh = parse_bvh(TINY)
    assert bvh.names == ("Hips", "Knee", "Foot") and bvh.parents == (-1, 0, 1)
    assert bvh.values.shape == (2, 12) and bvh.fps == pytest.approx(20.0)
    np.testing.assert_allclose(bvh.end_sites[2], [0, 0, 0.5])
    pos = bvh.global_positions()
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, 1, 3], [1, 0, 3]], atol=1e-12)
    # Frame 1: the hips yaw 90° about Z, taking the knee's (0, -1, 0) offset to (1, 0, 0); the
    # knee then pitches 90° about X, taking the foot's (0, -1, 0) to (0, 0, -1), unchanged by Rz.
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [2, 2, 3], [2, 2, 2]], atol=1e-12)


ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def _one_joint(order: str, angles: np.ndarray) -> str:
    chans = " ".join(f"{a}rotation" for a in order)
    rows = "\n".join(" ".join(f"{v:.9f}" for v in row) for row in angles)
    return (f"HIERARCHY\nROOT A\n{{\n OFFSET 0 0 0\n CHANNELS 3 {chans}\n JOINT B\n {{\n  OFFSET 0.3 -0.7 1.1\n"
            f"  CHANNELS 0\n  End Site\n  {{\n   OFFSET 0 0 0\n  }}\n }}\n}}\n"
            f"MOTION\nFrames: {len(angles)}\nFrame Time: 0.1\n{rows}\n")


@pytest.mark.parametrize("order", ORDERS)
def test_every_rotation_order_matches_scipy_intrinsic_euler(order: str) -> None:
    angles = np.random.default_rng(ORDERS.index(order)).uniform(-180, 180, (5, 3))
    bvh = parse_bvh(_one_joint(order, angles))
    expected = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    np.testing.assert_allclose(bvh.local_rotations()[:, 0], expected, atol=1e-9)
    np.testing.assert_allclose(bvh.global_positions()[:, 1], expected @ np.array([0.3, -0.7, 1.1]), atol=1e-9)


def test_position_channels_on_every_joint_replace_the_offset() -> None:
    text = TINY.replace("CHANNELS 3 Zrotation Yrotation Xrotation",
                        "CHANNELS 6 Zposition Xposition Yposition Zrotation Yrotation Xrotation")
    rows = ["0 0 0 0 0 0  -2 5 -7 0 0 0  0 0 -1 0 0 0", "0 0 0 0 0 0  -2 5 -7 0 0 90  0 0 -1 0 0 0"]
    text = text.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.05\n" + "\n".join(rows) + "\n"
    bvh = parse_bvh(text)
    assert [len(c) for c in bvh.channels] == [6, 6, 6]
    t = bvh.local_translations()
    np.testing.assert_allclose(t[0, 1], [5, -7, -2])  # channels are (Z, X, Y) = (-2, 5, -7)
    np.testing.assert_allclose(bvh.global_positions()[1, 2], [5, -7, -3], atol=1e-12)  # knee Rx90: -Y → -Z


def test_frame_count_mismatch_warns_and_uses_the_rows() -> None:
    with pytest.warns(UserWarning, match=r"<string>:22: 'Frames: 5' but 2 motion rows .*using the 2 rows"):
        bvh = parse_bvh(TINY.replace("Frames: 2", "Frames: 5"))
    assert bvh.num_frames == 2


def test_gzip_and_plain_files_read_the_same(tmp_path) -> None:
    import gzip

    (tmp_path / "a.bvh").write_text(TINY)
    with gzip.open(tmp_path / "a.bvh.gz", "wt") as f:
        f.write(TINY)
    np.testing.assert_array_equal(read_bvh(tmp_path / "a.bvh").values, read_bvh(tmp_path / "a.bvh.gz").values)
    (tmp_path / "bad.bvh.gz").write_bytes(b"\x1f\x8b\x08\x00garbage")
    with pytest.raises(BvhError, match="bad.bvh.gz:1: cannot read"):
        read_bvh(tmp_path / "bad.bvh.gz")


BROKEN = [
    (TINY.replace("HIERARCHY", "HIERARCH"), r":\d+: no HIERARCHY"),
    (TINY.replace("MOTION", "MOTON"), r":\d+: no MOTION"),
    (TINY.replace("  }\n}\nMOTION", "}\nMOTION"),
     r":20: MOTION reached .* expecting JOINT, End Site or '\}' closing 'Hips'"),
    (TINY.replace("  JOINT Knee\n  {", "  JOINT Knee\n"), r":8: expected '\{', found 'OFFSET'"),
    (TINY.replace("}\nMOTION", "}\n}\nMOTION"), r":21: unexpected '\}' after the root"),
    (TINY.replace("1 2 3 90 0 0 0 0 90 0 0 0", "1 2 3 90 0 0 0 0 90 0 0"),
     rf":{FIRST_ROW_LINE + 1}: motion row has 11"),
    (TINY.replace("1 2 3 90", "1 2 x3 90"), rf":{FIRST_ROW_LINE + 1}: non-numeric value 'x3'"),
    (TINY.replace("1 2 3 90", "1 2 nan 90"), rf":{FIRST_ROW_LINE + 1}: non-finite"),
    (TINY.split("1 2 3 0")[0], rf":{FIRST_ROW_LINE}: the file has no motion rows"),
    (TINY.replace("Frame Time: 0.05", "Frame Time: 0"), r":23: Frame Time must be a positive"),
    (TINY.replace("Frame Time: 0.05", "Frame Time: fast"), r":23: Frame Time must be a number"),
    (TINY.replace("Frame Time: 0.05", "Frame Rate: 20"), r":23: expected 'Frame Time: <number>'"),
    (TINY.replace("Frames: 2", "Frames 2"), r":22: expected 'Frames: <number>'"),
    (TINY.replace("OFFSET 0 -1 0\n    CHANNELS 3", "OFFSET 0 -1 zero\n    CHANNELS 3"),
     r":8: the OFFSET of 'Knee' needs 3"),
    (TINY.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation Wrotation", 1),
     r":9: unknown channel 'Wrotation'"),
    (TINY.replace("End Site", "End Sight"), r":14: expected 'End Site'"),
    (TINY.replace("}\nMOTION", "}\nROOT Other\nMOTION"), r":21: a second ROOT"),
]


@pytest.mark.parametrize(("text", "message"), BROKEN)
def test_broken_files_raise_bvh_error_naming_the_line(text: str, message: str) -> None:
    with pytest.raises(BvhError, match=message) as info:
        parse_bvh(text)
    assert isinstance(info.value, ValueError)


def _mutate(text: str, kind: int, where: float, junk: str) -> str:
    at = int(where * len(text))
    if kind == 0:  # truncation
        return text[:at]
    if kind == 1:  # a garbage token
        return text[:at] + f" {junk} " + text[at:]
    if kind == 2:  # a brace removed
        braces = [m.start() for m in re.finditer("[{}]", text)]
        i = braces[int(where * len(braces)) % len(braces)]
        return text[:i] + text[i + 1:]
    tokens = text.split(" ")  # a token dropped (changes counts)
    del tokens[int(where * len(tokens)) % len(tokens)]
    return " ".join(tokens)


@settings(max_examples=300, deadline=None)
@given(kind=st.integers(0, 3), where=st.floats(0, 1, exclude_max=True),
       junk=st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=1, max_size=6))
def test_fuzzed_files_parse_or_raise_bvh_error_with_a_line(kind: int, where: float, junk: str) -> None:
    text = _mutate(TINY, kind, where, junk)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            parse_bvh(text)
    except BvhError as e:
        assert re.match(r"<string>:\d+: ", str(e)), str(e)


def _random_rotations(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return Rotation.random(int(np.prod(shape)), random_state=rng).as_matrix().reshape(shape + (3, 3))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), frames=st.integers(1, 6), order=st.sampled_from(ORDERS),
       unit=st.sampled_from(["m", "cm"]), gz=st.booleans())
def test_write_then_read_round_trips(tmp_path, seed: int, frames: int, order: str, unit: str, gz: bool) -> None:
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-0.5, 0.5, (22, 3))
    root = rng.uniform(-3, 3, (frames, 3))
    rots = _random_rotations(rng, (frames, 22))
    path = tmp_path / f"rt_{seed}.bvh{'.gz' if gz else ''}"
    write_bvh(path, JOINT_NAMES, PARENTS, offsets, root, rots, 1 / 20, order=order, unit=unit)
    bvh = read_bvh(path)
    back = [bvh.names.index(n) for n in JOINT_NAMES]  # file order is depth-first
    scale = 100.0 if unit == "cm" else 1.0
    assert bvh.fps == pytest.approx(20.0) and bvh.parents[0] == -1
    np.testing.assert_allclose(bvh.offsets[back], offsets * scale, atol=1e-6)
    np.testing.assert_allclose(bvh.local_rotations()[:, back], rots, atol=1e-6)
    np.testing.assert_allclose(bvh.local_translations()[:, 0], root * scale, atol=1e-6)
    assert all(bvh.names[bvh.parents[back[j]]] == JOINT_NAMES[PARENTS[j]] for j in range(1, 22))


def test_write_bvh_refuses_bad_shapes(tmp_path) -> None:
    with pytest.raises(ValueError, match="rotations \\(F, J, 3, 3\\)"):
        write_bvh(tmp_path / "x.bvh", JOINT_NAMES, PARENTS, np.zeros((22, 3)), np.zeros((2, 3)),
                  np.zeros((2, 21, 3, 3)), 0.05)


def test_bvh_is_frozen() -> None:
    bvh = parse_bvh(TINY)
    assert isinstance(bvh, Bvh)
    with pytest.raises(AttributeError):
        bvh.frame_time = 1.0  # type: ignore[misc]


def test_rows_of_uneven_length_that_sum_right_are_still_refused() -> None:
    text = TINY.replace("1 2 3 0 0 0 0 0 0 0 0 0\n", "1 2 3 0 0 0 0 0 0 0 0 0 0\n").replace(
        "1 2 3 90 0 0 0 0 90 0 0 0", "1 2 3 90 0 0 0 0 90 0 0")
    with pytest.raises(BvhError, match=rf":{FIRST_ROW_LINE}: motion row has 13 values"):
        parse_bvh(text)


def test_the_files_precision_is_kept_and_written_back(tmp_path) -> None:
    from dno.motion.bvh_write import write_channels

    bvh = parse_bvh(TINY.replace("1 2 3 90 0 0", "1.25 2.5 3.125 90.0625 0 0"))
    assert bvh.decimals == 6  # never fewer than 6, whatever the rows show
    bvh = parse_bvh(TINY.replace("1 2 3 0 0 0", "1.123456789 2 3 0 0 0"))
    assert bvh.decimals == 9
    write_channels(tmp_path / "p.bvh", bvh.names, bvh.parents, bvh.offsets, bvh.channels, bvh.end_sites,
                   bvh.values, bvh.frame_time, bvh.decimals)
    back = read_bvh(tmp_path / "p.bvh")
    np.testing.assert_array_equal(back.values, bvh.values)
    assert back.names == bvh.names and back.channels == bvh.channels
    np.testing.assert_array_equal(back.end_sites[2], bvh.end_sites[2])


def test_windows_line_ends_and_a_byte_order_mark_read_the_same(tmp_path) -> None:
    (tmp_path / "crlf.bvh").write_bytes(TINY.replace("\n", "\r\n").encode())
    (tmp_path / "bom.bvh").write_bytes(b"\xef\xbb\xbf" + TINY.encode())
    for name in ("crlf.bvh", "bom.bvh"):
        np.testing.assert_array_equal(read_bvh(tmp_path / name).values, parse_bvh(TINY).values)


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "XZY", "YXZ", "YZX", "ZX", "Y"])
def test_euler_matrices_are_scipys_intrinsic_rotations(order):
    angles = np.random.default_rng(len(order)).uniform(-360, 360, (500, len(order)))
    expected = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    assert np.abs(euler_matrices(order, angles) - expected).max() < 1e-14
