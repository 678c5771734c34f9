"""Fuzzed broken BVH and .npy files: a clear EditError or a valid motion, never another exception;
through a session: the error, the session unchanged, and the session still working afterwards."""

from __future__ import annotations

import gzip
import io
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from editing import EditError
from editing.files import export_bvh, read_motion
from editing.motion import Motion
from tests import synth

OFFSETS = synth.offsets()
GARBAGE = ("nan", "inf", "-inf", "1e309", "-", "{", "}", "JOINT", "ROOT", "End", "Site", "", "x", "9" * 40, "-1",
           "CHANNELS", "0", "3.5.1", "MOTION", "Frames:", "\x00", "é")


def _valid_bvh() -> str:
    with tempfile.TemporaryDirectory() as d:
        path = export_bvh(Path(d) / "ok.bvh", Motion(synth.on_skeleton(12, OFFSETS), np.zeros((12, 263))), OFFSETS)
        return path.read_text()


VALID = _valid_bvh()


@st.composite
def broken_bvh(draw) -> bytes:
    lines = VALID.splitlines()
    kind = draw(st.sampled_from(("truncate", "drop", "token", "duplicate", "swap", "bytes", "gzip")))
    if kind == "truncate":
        return VALID.encode()[: draw(st.integers(0, len(VALID) - 1))]
    if kind in ("drop", "duplicate", "swap"):
        i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
        if kind == "drop":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[j])
        else:
            lines[i], lines[j] = lines[j], lines[i]
        return "\n".join(lines).encode()
    if kind == "token":
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(lines) - 1))
            words = lines[i].split() or [""]
            words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(GARBAGE))
            lines[i] = " ".join(words)
        return "\n".join(lines).encode()
    if kind == "bytes":
        return draw(st.binary(max_size=300)) + VALID.encode()[draw(st.integers(0, 200)) :]
    data = gzip.compress(VALID.encode())
    return data[: draw(st.integers(0, len(data) - 1))]


def _check(path: Path) -> None:
    """Reading either gives a valid motion or a clear EditError naming the file."""
    try:
        joints = read_motion(path, OFFSETS, 196)
    except EditError as e:
        assert path.name in str(e) and len(str(e)) < 2000
        return
    assert joints.ndim == 3 and joints.shape[1:] == (22, 3) and len(joints) >= 2 and np.all(np.isfinite(joints))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=broken_bvh())
def test_broken_bvh_files_give_clear_errors(tmp_path, data):
    name = "m.bvh.gz" if data[:2] == b"\x1f\x8b" else "m.bvh"
    path = tmp_path / name
    path.write_bytes(data)
    _check(path)


@st.composite
def broken_npy(draw) -> bytes:
    kind = draw(st.sampled_from(("shape", "dtype", "values", "truncate", "header", "pickle")))
    buf = io.BytesIO()
    if kind == "shape":
        shape = draw(st.lists(st.integers(0, 30), min_size=0, max_size=4))
        np.save(buf, np.zeros(shape, np.float32) + 0.5)
    elif kind == "dtype":
        dtype = draw(st.sampled_from(("complex64", "U3", "bool", "datetime64[s]", "S2")))
        np.save(buf, np.zeros((10, 22, 3), dtype))
    elif kind == "values":
        a = synth.on_skeleton(10, OFFSETS)
        a[draw(st.integers(0, 9))] = draw(st.sampled_from((np.nan, np.inf, 1e30, 0.0)))
        np.save(buf, a * draw(st.sampled_from((1.0, 100.0, 1e-3))))
    elif kind == "pickle":
        np.save(buf, np.array([{"joints": 1}], dtype=object), allow_pickle=True)
    else:
        np.save(buf, synth.on_skeleton(10, OFFSETS))
        raw = buf.getvalue()
        if kind == "truncate":
            return raw[: draw(st.integers(0, len(raw) - 1))]
        i = draw(st.integers(0, 120))
        return raw[:i] + draw(st.binary(min_size=1, max_size=8)) + raw[i + 8 :]
    return buf.getvalue()


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=broken_npy())
def test_broken_npy_files_give_clear_errors(tmp_path, data):
    path = tmp_path / "m.npy"
    path.write_bytes(data)
    _check(path)


def test_a_session_refuses_broken_files_and_carries_on(tmp_path, tiny_session):
    s = tiny_session()
    s.generate(seed=1, frames=12)
    s.wait()
    before = s.snapshot()
    cases = {"empty.bvh": b"", "binary.bvh": bytes(range(256)), "trunc.bvh": VALID.encode()[:400],
             "bad.bvh.gz": b"\x1f\x8b\x08\x00garbage", "object.npy": b"\x93NUMPY garbage", "noext.txt": b"hello"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        s.import_motion(tmp_path / name)
        with pytest.raises(EditError, match=name.replace(".", r"\.")):
            s.wait()
        assert s.snapshot().labels == before.labels and np.array_equal(s.motion.joints, before.motion.joints)
    s.drag("head", 3, (0.0, 1.6, 0.2))
    s.wait()
    assert len(s.snapshot().labels) == 2
    s.close()
