"""BVH motion files: read (`.bvh`, `.bvh.gz`), forward kinematics, write.

Semantics (as in Blender's and most DCC importers):
- Each joint's local translation is its OFFSET, except that position channels, on any joint,
  replace the OFFSET component of their axis for that frame. The Bandai files carry 6 channels on
  every joint; their root and hips positions come from channels, not OFFSETs.
- The rotation channels of a joint, in the order listed, are intrinsic Euler angles in degrees:
  `Zrotation Xrotation Yrotation` is `Rz @ Rx @ Ry`, i.e. scipy's `from_euler("ZXY", ...)`.
- Global: `p[j] = p[parent] + G[parent] @ t[j]`, `G[j] = G[parent] @ R[j]`, in file units.

Why not a PyPI package (checked: pybvh 0.9.0, bvhio 1.5.4, bvh 0.3, bvhtoolbox 0.1.3): pybvh
refuses position channels on non-root joints (every Bandai file) and pulls in matplotlib; bvhio
opens plain paths only (no gzip), raises SyntaxError rather than a ValueError, builds per-frame
joint objects (slow for 390k frames) and needs pyglm and spatial-transform; bvh 0.3 is a string
tokenizer with no kinematics; bvhtoolbox builds on it and adds transforms3d. None warns on a
frame-count mismatch with a stated fallback. A ~300-line parser with a vectorised motion block is
smaller than the glue any of them would need.
"""

from __future__ import annotations

import gzip
import re
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dno.motion.decimal_text import parse_fixed_decimals

_AXES = "XYZ"
_CHANNELS = {f"{a}{kind}" for a in _AXES for kind in ("position", "rotation")}
_FIX = "fix the file, or re-export it from your DCC tool"


class BvhError(ValueError):
    """A malformed BVH file; the message names the source, the line and what to do."""


@dataclass(frozen=True, eq=False)
class Bvh:
    """A parsed BVH file. Joints are in file (depth-first) order; lengths in file units.

    names (J,), parents (J,) with -1 for the root, offsets (J, 3), channels[j] the channel names of
    joint j, values (F, C) with C = total number of channels, columns in joint then channel order.
    end_sites maps a joint index to the OFFSET of its End Site (3,).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    values: np.ndarray
    end_sites: dict[int, np.ndarray]
    decimals: int = 6  # digits after the point in the motion rows (the file's precision)

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def local_translations(self) -> np.ndarray:
        """(F, J, 3): each joint's translation from its parent, offsets overridden by channels."""
        return local_translations(self.offsets, self.channels, self.values)

    def local_rotations(self) -> np.ndarray:
        """(F, J, 3, 3) local rotation matrices; identity for joints without rotation channels."""
        return local_rotations(self.channels, self.values)

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Global positions (F, J, 3) in file units and global rotations (F, J, 3, 3)."""
        return forward_kinematics(self.parents, self.local_translations(), self.local_rotations())

    def global_positions(self) -> np.ndarray:
        """(F, J, 3) joint positions in file units."""
        return self.global_transforms()[0]


def channel_starts(channels: Sequence[Sequence[str]]) -> list[int]:
    """The first column of each joint's channels in a motion row."""
    return [int(s) for s in np.cumsum([0] + [len(c) for c in channels])[:-1]]


def local_translations(offsets: np.ndarray, channels: Sequence[Sequence[str]], values: np.ndarray) -> np.ndarray:
    """(F, J, 3) float64: OFFSETs (J, 3), each component replaced by its position channel where the
    joint has one; values (F, C) are motion rows."""
    t = np.broadcast_to(np.asarray(offsets, np.float64), (len(values), len(offsets), 3)).copy()
    for j, (start, chans) in enumerate(zip(channel_starts(channels), channels, strict=True)):
        for k, ch in enumerate(chans):
            if ch.endswith("position"):
                t[:, j, _AXES.index(ch[0])] = values[:, start + k]
    return t


def local_rotations(channels: Sequence[Sequence[str]], values: np.ndarray,
                    joints: Sequence[int] | None = None) -> np.ndarray:
    """(F, len(joints), 3, 3) float64 local rotations of `joints` (default all) from motion rows (F, C):
    each joint's rotation channels, in the order listed, are intrinsic Euler angles in degrees;
    identity for a joint without rotation channels."""
    joints = range(len(channels)) if joints is None else joints
    starts = channel_starts(channels)
    rot = np.broadcast_to(np.eye(3), (len(values), len(joints), 3, 3)).copy()
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for slot, j in enumerate(joints):
        cols = [starts[j] + k for k, ch in enumerate(channels[j]) if ch.endswith("rotation")]
        if cols:
            groups.setdefault("".join(channels[j][c - starts[j]][0] for c in cols), []).append((slot, cols))
    # One call per distinct order: (F * joints_in_group, n_axes) angles at once.
    for order, members in groups.items():
        slots = [slot for slot, _ in members]
        angles = np.stack([values[:, cols] for _, cols in members], axis=1).astype(np.float64)
        rot[:, slots] = euler_matrices(order, angles.reshape(-1, len(order))).reshape(len(values), len(slots), 3, 3)
    return rot


def euler_matrices(order: str, degrees: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of intrinsic Euler angles degrees (N, len(order)) about the axes in `order`
    ("ZXY" is Rz @ Rx @ Ry): scipy's from_euler(order, degrees, degrees=True).as_matrix() within 1e-15,
    as products of the axis rotations (scipy goes through quaternions: 2-3x slower on a long take)."""
    rad = np.deg2rad(degrees)
    cos, sin = np.cos(rad), np.sin(rad)
    out = None
    for k, axis in enumerate(order):
        i = _AXES.index(axis)
        j, m = (i + 1) % 3, (i + 2) % 3  # the plane it turns, in the right-handed order
        turn = np.zeros((len(rad), 3, 3))
        turn[:, i, i] = 1.0
        turn[:, j, j] = turn[:, m, m] = cos[:, k]
        turn[:, j, m], turn[:, m, j] = -sin[:, k], sin[:, k]
        out = turn if out is None else out @ turn
    return out


def forward_kinematics(parents: Sequence[int], translations: np.ndarray,
                       rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (F, J, 3) and rotations (F, J, 3, 3) from local translations (F, J, 3) and
    rotations (F, J, 3, 3); parents[j] < j, -1 for a root: p[j] = p[parent] + G[parent] @ t[j]."""
    pos, glob = np.empty_like(translations), np.empty_like(rotations)
    for j, p in enumerate(parents):
        if p < 0:
            pos[:, j], glob[:, j] = translations[:, j], rotations[:, j]
        else:
            pos[:, j] = pos[:, p] + np.einsum("fik,fk->fi", glob[:, p], translations[:, j])
            glob[:, j] = glob[:, p] @ rotations[:, j]
    return pos, glob


class _Tokens:
    """The HIERARCHY section as a stream of (token, line number)."""

    def __init__(self, lines: Sequence[str], first_line: int, source: str) -> None:
        self.items = [(tok, first_line + i) for i, line in enumerate(lines) for tok in line.split()]
        self.pos, self.source = 0, source
        self.end_line = first_line + len(lines)  # the MOTION line

    def error(self, problem: str, line: int | None = None) -> BvhError:
        return BvhError(f"{self.source}:{line or self.line}: {problem}; {_FIX}")

    @property
    def line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.end_line

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise self.error(f"MOTION reached (or the file ended) while expecting {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, word: str) -> None:
        line, tok = self.line, self.next(repr(word))
        if tok != word:
            raise self.error(f"expected {word!r}, found {tok!r}", line)

    def numbers(self, n: int, what: str) -> list[float]:
        out = []
        for _ in range(n):
            line, tok = self.line, self.next(f"{n} numbers for {what}")
            try:
                out.append(float(tok))
            except ValueError:
                raise self.error(f"{what} needs {n} numbers, found {tok!r}", line) from None
        return out


def _parse_joint(tk: _Tokens, parent: int, out: dict) -> None:
    """Parse `name { OFFSET ... CHANNELS ... children }` after the ROOT/JOINT keyword."""
    line = tk.line
    name = tk.next("a joint name")
    while tk.pos < len(tk.items) and tk.items[tk.pos][1] == line and tk.items[tk.pos][0] != "{":
        name += " " + tk.next("a joint name")  # names with spaces ("Bip01 L Thigh") run to the end of the line
    tk.expect("{")
    index = len(out["names"])
    tk.expect("OFFSET")
    offset = tk.numbers(3, f"the OFFSET of {name!r}")
    chans: tuple[str, ...] = ()
    if tk.pos < len(tk.items) and tk.items[tk.pos][0] == "CHANNELS":
        tk.next("CHANNELS")
        line, count = tk.line, tk.next("a channel count")
        if not count.isdigit():
            raise tk.error(f"CHANNELS of {name!r} needs a count, found {count!r}", line)
        chans = tuple(tk.next(f"{count} channel names") for _ in range(int(count)))
        bad = [c for c in chans if c not in _CHANNELS]
        if bad:
            raise tk.error(f"unknown channel {bad[0]!r} on {name!r} (expected e.g. Xposition, Zrotation)", line)
    out["names"].append(name)
    out["parents"].append(parent)
    out["offsets"].append(offset)
    out["channels"].append(chans)
    while True:
        line, tok = tk.line, tk.next(f"JOINT, End Site or '}}' closing {name!r}")
        if tok == "}":
            return
        if tok == "JOINT":
            _parse_joint(tk, index, out)
        elif tok == "End":
            line, tok = tk.line, tk.next("'Site'")
            if tok.lower() != "site":
                raise tk.error(f"expected 'End Site', found 'End {tok}'", line)
            tk.expect("{")
            tk.expect("OFFSET")
            out["end_sites"][index] = np.array(tk.numbers(3, f"the End Site OFFSET of {name!r}"))
            tk.expect("}")
        else:
            raise tk.error(f"unexpected {tok!r} inside joint {name!r} (a missing '}}'?)", line)


def _find_line(lines: Sequence[str], word: str, start: int, source: str) -> int:
    for i in range(start, len(lines)):
        if lines[i].strip().upper().startswith(word):
            return i
    raise BvhError(f"{source}:{len(lines)}: no {word} section found; a BVH file needs "
                   f"HIERARCHY, then MOTION with Frames: and Frame Time:; {_FIX}")


def _header_value(line: str, key: str, lineno: int, source: str) -> float:
    head, _, value = line.partition(":")
    if " ".join(head.split()).lower() != key.lower() or not value.strip():
        raise BvhError(f"{source}:{lineno}: expected '{key}: <number>', found {line.strip()!r}; {_FIX}")
    try:
        return float(value)
    except ValueError:
        raise BvhError(f"{source}:{lineno}: {key} must be a number, found {value.strip()!r}; {_FIX}") from None


def _locate_bad_row(rows: Sequence[str], first_line: int, width: int, source: str) -> BvhError:
    """The slow path, only after the fast parse failed: find the first bad row and say why."""
    for i, row in enumerate(rows):
        toks = row.split()
        if not toks:
            continue
        if len(toks) != width:
            return BvhError(f"{source}:{first_line + i}: motion row has {len(toks)} values, the hierarchy "
                            f"declares {width} channels; the file is truncated or its CHANNELS are wrong")
        for tok in toks:
            try:
                float(tok)
            except ValueError:
                return BvhError(f"{source}:{first_line + i}: non-numeric value {tok!r} in the motion data; {_FIX}")
    return BvhError(f"{source}:{first_line}: the motion data could not be read as numbers; {_FIX}")


def _next_line(lines: Sequence[str], start: int) -> int:
    """Index of the first non-blank line at or after `start` (len(lines) if none)."""
    while start < len(lines) and not lines[start].strip():
        start += 1
    return start


def _parse_motion(lines: Sequence[str], motion: int, width: int, body: str,
                  source: str) -> tuple[float, np.ndarray, int]:
    """Frames:, Frame Time: (in `lines`, after the MOTION line) and the (F, width) value rows of `body`,
    the text after the Frame Time line. The rows are parsed in one pass (dno.motion.decimal_text, else
    numpy's float parse); only a failed parse splits them into lines to say which one is wrong."""
    i_frames = _next_line(lines, motion + 1)
    i_time = _next_line(lines, i_frames + 1)
    frames = _header_value(lines[i_frames] if i_frames < len(lines) else "", "Frames", i_frames + 1, source)
    frame_time = _header_value(lines[i_time] if i_time < len(lines) else "", "Frame Time", i_time + 1, source)
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise BvhError(f"{source}:{i_time + 1}: Frame Time must be a positive number of seconds, "
                       f"found {frame_time}; {_FIX}")
    first = i_time + 2
    if re.search(r"\S", body) is None:
        raise BvhError(f"{source}:{first}: the file has no motion rows (zero frames); export at least one frame")
    if width == 0:
        raise BvhError(f"{source}:{first}: no joint has CHANNELS, so the motion rows say nothing; {_FIX}")
    flat = parse_fixed_decimals(body)  # the usual %.Nf rows, fast; anything else the general way below
    if flat is None:
        try:
            with warnings.catch_warnings():  # numpy warns (DeprecationWarning) where a token is not a number
                warnings.simplefilter("error", DeprecationWarning)
                flat = np.fromstring(body, dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError):
            raise _locate_bad_row(body.splitlines(), first, width, source) from None
    ends = _end_rows(body)
    if flat.size % width or any(len(row.split()) != width for row in ends):  # uneven rows that sum right: ends
        raise _locate_bad_row(body.splitlines(), first, width, source)
    values = flat.reshape(-1, width)
    if not np.isfinite(values).all():
        bad = int(np.argwhere(~np.isfinite(values))[0, 0])
        rownum = [i for i, r in enumerate(body.splitlines()) if r.strip()][bad]
        raise BvhError(f"{source}:{first + rownum}: non-finite value (nan/inf) in the motion data; {_FIX}")
    if frames != values.shape[0]:
        warnings.warn(f"{source}:{i_frames + 1}: 'Frames: {frames:g}' but {values.shape[0]} motion rows "
                      f"follow; using the {values.shape[0]} rows present", stacklevel=3)
    return frame_time, values, _decimals(_head_rows(body) + ends)


def _head_rows(body: str, count: int = 64) -> list[str]:
    """Up to `count` non-blank rows from the start of the motion text."""
    return [r for r in body[: 200 * count * 16].splitlines()[:count] if r.strip()]


def _end_rows(body: str) -> list[str]:
    """The first and the last non-blank motion rows."""
    head = _head_rows(body, 1)
    tail = [r for r in body[-65536:].splitlines() if r.strip()]
    return head[:1] + tail[-1:]


def _decimals(rows: Sequence[str]) -> int:
    """Digits to write the motion back with: at least 6, more where sampled rows carry more (at most 9)."""
    digits = [len(tok.partition(".")[2]) for row in rows for tok in row.split() if "e" not in tok.lower()]
    return int(min(max(digits + [6]), 9))


def _split_header(text: str) -> tuple[list[str], str]:
    """The lines up to the Frame Time line (the second non-blank line after MOTION) and the text after it.
    Only the header is split into lines: a 10-minute take's rows stay one string."""
    found = re.search(r"^[ \t]*MOTION[ \t]*\r?$", text, re.M)
    if found is None:
        return text.splitlines(), ""
    after = text[found.end(): found.end() + 8192].splitlines(keepends=True)
    seen, used = 0, 0
    for line in after[1:] if after and not after[0].strip() else after:
        used += len(line)
        seen += bool(line.strip())
        if seen == 2:
            break
    cut = found.end() + used + (len(after[0]) if after and not after[0].strip() else 0)
    return text[:cut].splitlines(), text[cut:]


def parse_bvh(text: str, source: str = "<string>") -> Bvh:
    """Parse BVH text. Raises BvhError (a ValueError) naming `source`, the line and the problem."""
    lines, body = _split_header(text)
    top = _find_line(lines, "HIERARCHY", 0, source)
    motion = _find_line(lines, "MOTION", top + 1, source)
    tk = _Tokens(lines[top + 1:motion], top + 2, source)
    out: dict = {"names": [], "parents": [], "offsets": [], "channels": [], "end_sites": {}}
    tk.expect("ROOT")
    _parse_joint(tk, -1, out)
    if tk.pos < len(tk.items):
        tok, line = tk.items[tk.pos]
        problem = "a second ROOT (only one skeleton per file is supported)" if tok == "ROOT" else \
            f"unexpected {tok!r} after the root joint closed (an extra '}}'?)"
        raise tk.error(problem, line)
    width = sum(len(c) for c in out["channels"])
    frame_time, values, decimals = _parse_motion(lines, motion, width, body, source)
    return Bvh(tuple(out["names"]), tuple(out["parents"]), np.array(out["offsets"], dtype=np.float64),
               tuple(out["channels"]), float(frame_time), values, out["end_sites"], decimals)


def read_bvh(path: str | Path) -> Bvh:
    """Read a `.bvh` or gzip-compressed `.bvh.gz` file (see `parse_bvh`)."""
    path = Path(path)
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8-sig") as f:  # -sig: a byte-order mark is dropped
                text = f.read()
        else:
            text = path.read_text(encoding="utf-8-sig")
    except (EOFError, zlib.error, gzip.BadGzipFile, UnicodeDecodeError) as e:
        raise BvhError(f"{path}:1: cannot read the file as {'gzip-compressed ' if path.suffix == '.gz' else ''}"
                       f"text ({e}); check that it is a complete, uncorrupted BVH file") from e
    return parse_bvh(text, str(path))


from dno.motion.bvh_write import write_bvh  # noqa: E402,F401 (the one BVH writer; re-exported)
