"""The fast parse of fixed-decimal motion rows gives numpy's float parse bit for bit, or declines."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dno.motion.bvh import BvhError, parse_bvh
from dno.motion.decimal_text import parse_fixed_decimals


def bits(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, np.float64).view(np.int64)  # -0.0 and 0.0 differ here


@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=60), st.integers(0, 9),
       st.sampled_from([" ", "\t", "  ", "\n", " \r\n"]))
def test_same_doubles_as_numpy(values, decimals, sep):
    text = sep.join(f"{v:.{decimals}f}" for v in values) + "\n"
    if decimals == 0:  # "%.0f" has no dot: not this parser's
        assert parse_fixed_decimals(text) is None
        return
    assert np.array_equal(bits(parse_fixed_decimals(text)), bits(np.fromstring(text, sep=" ")))


def test_negative_zero_keeps_its_sign():
    text = "-0.000 0.000 -00.000 +0.000 -.000 -1.500\n"
    assert np.array_equal(bits(parse_fixed_decimals(text)), bits(np.fromstring(text, sep=" ")))


@pytest.mark.parametrize("text", ["1.5 2.25", "1.50 nan", "1.5e3 2.0", "1.2.3 4", "1.2 3", "1.5 -", "12 1.5",
                                  "12345678901234567.0", "1.5 2,5", "1.5 \u00e92.5", "", "  \n"])
def test_declines_what_it_does_not_cover(text):
    assert parse_fixed_decimals(text) is None


def test_many_chunks(monkeypatch):
    from dno.motion import decimal_text

    monkeypatch.setattr(decimal_text, "_CHUNK_CHARS", 64)
    rng = np.random.default_rng(0)
    rows = rng.uniform(-200, 200, (500, 7))
    text = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n"
    assert np.array_equal(bits(parse_fixed_decimals(text)), bits(np.fromstring(text, sep=" ")))
    assert parse_fixed_decimals(text.replace("\n", " 1.5e2\n", 250)) is None  # one chunk declines: all do


HEAD = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Zrotation Xrotation\n End Site\n {\n" \
       "  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 3\nFrame Time: 0.0333333\n"


def test_bvh_rows_fast_and_general_agree():
    fixed = HEAD + "1.000000 -0.500000 2.250000\n0.000000 -0.000000 3.000000\n4.500000 5.000000 -6.125000\n"
    general = HEAD + "1 -0.5 2.25\n0 -0 3\n4.5 5e0 -6.125\n"  # not fixed decimals: numpy's parse
    assert np.array_equal(bits(parse_bvh(fixed).values), bits(parse_bvh(general).values))


@pytest.mark.parametrize("rows, where, what", [
    ("1.000000 2.000000 3.000000\n4.000000 5.000000\n", ":15:", "2 values"),
    ("1.000000 2.000000 3.000000\n4.000000 nan 6.000000\n", ":15:", "non-finite"),
    ("1.000000 2.000000 3.000000\n4.000000 x.000000 6.000000\n", ":15:", "non-numeric"),
])
def test_bad_rows_still_name_the_line(rows, where, what):
    with pytest.raises(BvhError, match=what) as e:
        parse_bvh(HEAD + rows, "take.bvh")
    assert f"take.bvh{where}" in str(e.value)
