"""ASF/AMC (the VICON skeleton + motion format CMU and HDM05 publish in) → a `Take`.

ASF: bones with a rest `direction` (world frame) and `length`, an `axis` (Euler angles and order
of the bone's own frame C), the `dof` it moves in, and a `:hierarchy`. AMC: per frame, each bone's
DOF values. The pose, as the format defines it: a bone's world rotation is
`G = G_parent C M C^T`, with M the DOF rotation (about fixed axes, in the order listed), and its
end is `start + G (direction * length)`.

The take is its exact BVH equivalent: a joint per bone, placed at the bone's start (OFFSET = the
parent bone's direction * length, an End Site at a leaf's end), with local rotation C M C^T as
`Zrotation Yrotation Xrotation` channels (none for a bone without DOFs) and the root's position
and rotation channels; so the take writes as BVH on the actor's own skeleton and reads back the
same. Units: ASF `length` L means metres per unit = 0.0254 / L (CMU's 0.45: 1/0.45 inch).
AMC files carry no frame rate: it is taken from a `_120` style suffix of the file name, else 120.
"""

from __future__ import annotations

import gzip
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh_write import euler_degrees
from dno.motion.retarget import UNITS
from dno.motion.take import Take, TakeError, compact

_ROT = ("Zrotation", "Yrotation", "Xrotation")
_DEFAULT_FPS = 120.0


@dataclass(frozen=True)
class Bone:
    """One ASF bone: direction (3,) unit vector in the world rest frame, length in file units,
    axis (3, 3) the bone frame C, dofs e.g. ('rx', 'ry', 'rz')."""

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    dofs: tuple[str, ...]


@dataclass(frozen=True)
class Asf:
    """A parsed ASF: bones by name (the root included, length 0), parent of each, length unit,
    degrees or radians, and the root's DOF order (e.g. TX TY TZ RX RY RZ)."""

    bones: dict[str, Bone]
    parents: dict[str, str]
    length_unit: float
    degrees: bool
    root_order: tuple[str, ...]


def _read_text(path: Path) -> str:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", errors="replace") as f:
                return f.read()
        return path.read_text(errors="replace")
    except (OSError, EOFError, zlib.error) as e:
        raise TakeError(f"{path}: cannot read the file ({e}); check it is a complete ASF/AMC file") from e


def _axis(angles: list[float], order: str, degrees: bool) -> np.ndarray:
    return Rotation.from_euler(order.lower(), angles, degrees=degrees).as_matrix()


def _sections(text: str) -> dict[str, list[tuple[int, str]]]:
    """':keyword' sections of an ASF → their (line number, line) bodies."""
    out: dict[str, list[tuple[int, str]]] = {}
    current = None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        if s.startswith(":"):
            key, _, rest = s[1:].partition(" ")
            current = out.setdefault(key.lower(), [])
            if rest.strip():
                current.append((n, rest.strip()))
        elif current is not None:
            current.append((n, s))
    return out


def _bone(lines: list[tuple[int, str]], degrees: bool, source: str) -> Bone:
    fields: dict[str, list[str]] = {}
    for n, line in lines:
        key, *rest = line.split()
        fields[key.lower()] = rest
        fields.setdefault("_line", [str(n)])
    try:
        name = fields["name"][0]
        direction = np.array([float(v) for v in fields["direction"][:3]])
        length = float(fields["length"][0])
        axis_vals = fields.get("axis", ["0", "0", "0", "XYZ"])
        axis = _axis([float(v) for v in axis_vals[:3]], axis_vals[3] if len(axis_vals) > 3 else "XYZ", degrees)
    except (KeyError, IndexError, ValueError) as e:
        raise TakeError(f"{source}:{fields.get('_line', ['?'])[0]}: a bone lacks a readable name, direction, length "
                        f"or axis ({e}); fix the ASF file") from None
    dofs = tuple(d.lower() for d in fields.get("dof", []))
    if any(d not in ("rx", "ry", "rz", "tx", "ty", "tz", "l") for d in dofs):
        raise TakeError(f"{source}: bone {name!r} has an unknown dof in {dofs}")
    return Bone(name, direction, length, axis, dofs)


def parse_asf(text: str, source: str = "<asf>") -> Asf:
    """Parse ASF text; TakeError names the file, line and problem."""
    sec = _sections(text)
    units = {ln.split()[0].lower(): ln.split()[1] for _, ln in sec.get("units", []) if len(ln.split()) > 1}
    degrees = units.get("angle", "deg").lower().startswith("deg")
    length_unit = float(units.get("length", 1.0))
    root = {ln.split()[0].lower(): ln.split()[1:] for _, ln in sec.get("root", [])}
    root_order = tuple(v.lower() for v in root.get("order", "TX TY TZ RX RY RZ".split()))
    root_axis = _axis([float(v) for v in root.get("orientation", ["0", "0", "0"])],
                      root.get("axis", ["XYZ"])[0], degrees)
    bones = {"root": Bone("root", np.zeros(3), 0.0, root_axis, root_order)}
    block: list[tuple[int, str]] = []
    for n, line in sec.get("bonedata", []):
        if line.lower() == "begin":
            block = []
        elif line.lower() == "end":
            bone = _bone(block, degrees, source)
            bones[bone.name] = bone
        else:
            block.append((n, line))
    parents: dict[str, str] = {}
    for n, line in sec.get("hierarchy", []):
        words = line.split()
        if words[0].lower() in ("begin", "end"):
            continue
        for child in words[1:]:
            missing = words[0] if words[0] not in bones else child
            if missing not in bones:
                raise TakeError(f"{source}:{n}: the hierarchy names a bone {missing!r} that :bonedata does not "
                                f"define; fix the ASF file")
            parents[child] = words[0]
    if len(bones) < 2 or not parents:
        raise TakeError(f"{source}: no :bonedata or :hierarchy found; is this an ASF skeleton file?")
    return Asf(bones, parents, length_unit, degrees, root_order)


def _bone_order(asf: Asf) -> list[str]:
    """Bones depth-first from the root, children in the order the hierarchy lists them."""
    kids: dict[str, list[str]] = {}
    for child, parent in asf.parents.items():
        kids.setdefault(parent, []).append(child)
    order, stack = [], ["root"]
    while stack:
        b = stack.pop()
        order.append(b)
        stack += kids.get(b, [])[::-1]
    return order


def parse_amc(text: str, asf: Asf, source: str = "<amc>") -> dict[str, np.ndarray]:
    """Per bone, its DOF values (F, n_dofs) from AMC text. Every frame must list the same bones in the
    same order (as every AMC exporter writes them); a frame that does not is reported by number."""
    body = re.split(r"^\s*:DEGREES\s*$|^\s*:RADIANS\s*$", text, maxsplit=1, flags=re.M | re.I)[-1]
    body = "\n".join(ln for ln in body.splitlines() if ln.strip() and not ln.lstrip().startswith(("#", ":")))
    names = re.findall(r"^\s*([A-Za-z_][^\s]*)", body, flags=re.M)
    frames = len(re.findall(r"^\s*\d+\s*$", body, flags=re.M))
    if frames == 0:
        raise TakeError(f"{source}: no frames (a line with a frame number, then one line per bone); "
                        f"export at least one frame")
    if len(names) % frames:
        raise TakeError(f"{source}: {len(names)} bone lines over {frames} frames: the frames list different bones "
                        f"(or the file is truncated); re-export it")
    layout = names[: len(names) // frames]
    if names != layout * frames:
        bad = next(i for i, n in enumerate(names) if n != layout[i % len(layout)]) // len(layout) + 1
        raise TakeError(f"{source}: frame {bad} lists its bones differently from frame 1; re-export the file")
    unknown = [n for n in layout if n not in asf.bones]
    if unknown:
        raise TakeError(f"{source}: bones {unknown} are not in the ASF skeleton; is it the right actor's ASF?")
    width = 1 + sum(len(asf.bones[n].dofs) for n in layout)
    numbers = re.sub(r"^\s*[A-Za-z_][^\s]*", " ", body, flags=re.M)
    flat = np.fromstring(numbers, dtype=np.float64, sep=" ")
    if flat.size != frames * width:
        raise TakeError(f"{source}: {flat.size} numbers where {frames} frames of {width} are due: a bone line has "
                        f"the wrong number of values or a value is not a number; re-export the file")
    values = flat.reshape(frames, width)
    if not np.isfinite(values).all():
        frame = int(np.argwhere(~np.isfinite(values))[0, 0]) + 1
        raise TakeError(f"{source}: frame {frame} holds a non-finite value (nan/inf); fix the file")
    out, col = {}, 1
    for n in layout:
        k = len(asf.bones[n].dofs)
        out[n] = values[:, col:col + k]
        col += k
    return out


def _dof_rotation(bone: Bone, vals: np.ndarray, degrees: bool) -> np.ndarray:
    """(F, 3, 3) C M C^T of a bone's DOF values (F, n_dofs)."""
    rot = [i for i, d in enumerate(bone.dofs) if d[0] == "r"]
    if not rot:
        return np.broadcast_to(np.eye(3), (len(vals), 3, 3))
    order = "".join(bone.dofs[i][1] for i in rot)
    m = Rotation.from_euler(order, vals[:, rot], degrees=degrees).as_matrix()
    return np.einsum("ij,fjk,lk->fil", bone.axis, m, bone.axis)


def find_asf(amc: Path) -> Path:
    """The ASF beside an AMC: the one whose name (without .asf) starts the AMC's, else the only one."""
    candidates = sorted(amc.parent.glob("*.asf")) + sorted(amc.parent.glob("*.asf.gz"))
    stem = lambda p: p.name.split(".asf")[0]  # noqa: E731
    fitting = [p for p in candidates if amc.name.startswith(stem(p) + "_") or amc.name.startswith(stem(p) + ".")]
    if fitting:
        return max(fitting, key=lambda p: len(stem(p)))
    if len(candidates) == 1:
        return candidates[0]
    raise TakeError(f"{amc}: which skeleton? {len(candidates)} .asf files beside it and none named like it; "
                    f"pass asf= (the actor's ASF file)")


def read_amc_take(path: str | Path, asf: str | Path | None = None, unit: str | float | None = None) -> Take:
    """An AMC take on its ASF skeleton as a Take (see the module docstring)."""
    path = Path(path)
    asf_path = Path(asf) if asf is not None else find_asf(path)
    skeleton = parse_asf(_read_text(asf_path), str(asf_path))
    dofs = parse_amc(_read_text(path), skeleton, str(path))
    order = _bone_order(skeleton)
    index = {b: j for j, b in enumerate(order)}
    parents = tuple(index[skeleton.parents[b]] if b != "root" else -1 for b in order)
    tips = {b: skeleton.bones[b].direction * skeleton.bones[b].length for b in order}
    offsets = np.array([np.zeros(3) if b == "root" else tips[skeleton.parents[b]] for b in order])
    leaves = set(order) - set(skeleton.parents.values())
    end_sites = {index[b]: tips[b] for b in leaves}
    frames = len(next(iter(dofs.values())))
    channels, blocks = [], []
    for b in order:
        bone, vals = skeleton.bones[b], dofs.get(b, np.zeros((frames, 0)))
        moves = any(d[0] == "r" for d in bone.dofs) and b in dofs
        chans: tuple[str, ...] = _ROT if moves else ()
        block = [euler_degrees(_dof_rotation(bone, vals, skeleton.degrees), "ZYX")] if moves else []
        if b == "root":
            pos = [vals[:, bone.dofs.index(f"t{a}")] if f"t{a}" in bone.dofs else np.zeros(frames) for a in "xyz"]
            chans, block = ("Xposition", "Yposition", "Zposition") + chans, [np.stack(pos, axis=1)] + block
        channels.append(chans)
        blocks += block
    rate = re.search(r"_(\d+)\.amc", path.name)
    fps = float(rate.group(1)) if rate else _DEFAULT_FPS
    metres = 0.0254 / skeleton.length_unit
    if unit is not None:
        metres = UNITS[unit] if isinstance(unit, str) and unit in UNITS else float(unit)
    return Take(tuple(order), parents, offsets, tuple(channels), end_sites, 1.0 / fps,
                compact(np.concatenate(blocks, axis=1), 6), metres, "cmu" if skeleton.length_unit == 0.45 else "given",
                6, str(path), "amc", {"asf": str(asf_path), "amc_bones": tuple(dofs)})


def write_amc(path: str | Path, take: Take) -> None:
    """Write an AMC take (read by `read_amc_take`) back as AMC for its ASF (`take.meta["asf"]`): each
    bone's DOF values from its local rotation, M = C^T R C, in the bones' original order. A bone with
    fewer than three rotation DOFs keeps the part of an edit it can express (exact when unedited)."""
    if take.kind != "amc" or "asf" not in take.meta:
        raise TakeError(f"{take.source}: only a take read from AMC can be written as AMC; write .bvh instead")
    asf_path = Path(str(take.meta["asf"]))
    skeleton = parse_asf(_read_text(asf_path), str(asf_path))
    from dno.motion.bvh import channel_starts, local_rotations

    rows, starts = take.rows(), channel_starts(take.channels)
    columns = []
    for b in take.meta.get("amc_bones", take.names):
        bone, j = skeleton.bones[b], take.names.index(b)
        rot = [d for d in bone.dofs if d[0] == "r"]
        if rot:
            local = local_rotations(take.channels, rows, [j])[:, 0]
            m = np.einsum("ji,fjk,kl->fil", bone.axis, local, bone.axis)
            order = "".join(d[1] for d in rot) + "".join(a for a in "xyz" if f"r{a}" not in rot)
            angles = Rotation.from_matrix(m).as_euler(order, degrees=skeleton.degrees)[:, : len(rot)]
        out = []
        for d in bone.dofs:
            if d[0] == "t":
                out.append(rows[:, starts[j] + take.channels[j].index(f"{d[1].upper()}position")])
            elif d[0] == "r":
                out.append(angles[:, rot.index(d)])
            else:
                out.append(np.zeros(take.num_frames))
        columns.append((b, np.stack(out, axis=1)))
    lines = ["#!OML:ASF " + asf_path.name, ":FULLY-SPECIFIED", ":DEGREES" if skeleton.degrees else ":RADIANS"]
    for f in range(take.num_frames):
        lines.append(str(f + 1))
        lines += [b + " " + " ".join(f"{v:.6f}" for v in vals[f]) for b, vals in columns]
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
