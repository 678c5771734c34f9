"""Which source joints are the prior's 22 t2m joints: built-in maps, name heuristics, user maps.

A joint map is {t2m joint name: source joint name, or ((name, weight), ...) with weights summing
to 1}; `map_matrix` turns it into one (22, J) matrix (t2m joints = W @ source joints).
`resolve_joint_map` picks the map for a skeleton, in this order: the map given (a dict, or the
path of a small JSON file of the same shape), a built-in map whose joints all exist (`MAPS`, the
ones the shipped prior was trained through), then name heuristics (`guess_joint_map`): sides from
left/right/L/R prefixes and suffixes (`LeftArm`, `Shoulder_L`, `CC_Base_L_Thigh`, ASF's `lhumerus`),
parts from synonyms (upleg/thigh/femur, forearm/lowerarm/radius, ...), namespaces dropped
(`mixamorig:`), and the spine interpolated along the pelvis → neck path, so a rig with one, two
or five spine joints maps the same way. What cannot be mapped raises `JointMapError`, which lists
the 22 joints needed, the names found and how to give a map.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dno.motion.skeleton import JOINT_NAMES

# A t2m joint is a source joint name, or a weighted point ((name, weight), ...) with weights summing to 1.
JointSpec = str | tuple[tuple[str, float], ...]
JointMap = Mapping[str, JointSpec]


class JointMapError(ValueError):
    """The skeleton's joints could not be mapped onto the 22 t2m joints; the message says how to map them."""


def _sided(left: str, right: str, table: Mapping[str, str]) -> dict[str, JointSpec]:
    """Expand {t2m suffix: source pattern with {s}} for both sides."""
    out: dict[str, JointSpec] = {}
    for part, pattern in table.items():
        out[f"left_{part}"] = pattern.format(s=left)
        out[f"right_{part}"] = pattern.format(s=right)
    return out


BANDAI_MAP: dict[str, JointSpec] = {
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "spine3": (("Chest", 0.5), ("Neck", 0.5)),
    "neck": "Neck", "head": "Head",
    **_sided("L", "R", {"hip": "UpperLeg_{s}", "knee": "LowerLeg_{s}", "ankle": "Foot_{s}", "foot": "Toes_{s}",
                        "collar": "Shoulder_{s}", "shoulder": "UpperArm_{s}", "elbow": "LowerArm_{s}",
                        "wrist": "Hand_{s}"}),
}
# CMU / cgspeed: LeftShoulder sits on Spine1 (zero OFFSET) and Neck on Spine1 too, so the collars
# are put halfway out to the shoulder and spine3 a quarter of the way from Spine1 up to Neck1.
CMU_MAP: dict[str, JointSpec] = {
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": (("Spine1", 0.75), ("Neck1", 0.25)),
    "neck": "Neck1", "head": "Head",
    **_sided("Left", "Right", {"hip": "{s}UpLeg", "knee": "{s}Leg", "ankle": "{s}Foot", "foot": "{s}ToeBase",
                               "shoulder": "{s}Arm", "elbow": "{s}ForeArm", "wrist": "{s}Hand"}),
    "left_collar": (("LeftShoulder", 0.5), ("LeftArm", 0.5)),
    "right_collar": (("RightShoulder", 0.5), ("RightArm", 0.5)),
}
# Files this project writes (dno.motion.bvh.write_bvh with dno.motion.skeleton.JOINT_NAMES); SMPL's names too.
T2M_MAP: dict[str, JointSpec] = {name: name for name in JOINT_NAMES}
MAPS: dict[str, dict[str, JointSpec]] = {"bandai": BANDAI_MAP, "cmu": CMU_MAP, "t2m": T2M_MAP}

# Synonyms of each sided part, most specific first; resolved in this order so that an ambiguous
# name ("shoulder": a clavicle in Mixamo, an upper arm in SMPL / Vicon) goes where it is still free.
_SIDED_PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("wrist", ("wrist", "hand")),
    ("elbow", ("elbow", "forearm", "lowerarm", "radius", "loarm")),
    ("shoulder", ("upperarm", "arm", "humerus", "uparm", "shoulder")),
    ("collar", ("clavicle", "collar", "collarbone", "shoulder")),
    ("knee", ("knee", "lowerleg", "calf", "shin", "tibia", "loleg", "leg")),
    ("hip", ("upleg", "upperleg", "thigh", "femur", "hip", "upperlegs")),
    ("ankle", ("ankle", "foot")),
    ("foot", ("toebase", "toe", "toes", "ball", "foot", "toe0")),
)
_PELVIS = ("hips", "pelvis", "hip", "root")
_NECK = ("neck", "lowerneck", "necktwist", "neckbase")
_HEAD = ("head",)
_PREFIXES = {"cc", "base", "bip01", "bip", "mixamorig", "joint", "def", "rl", "b", "bone", "rig"}
# Where t2m's spine1..3 sit along the pelvis → neck path (fractions of its length, assets/skeleton.json).
SPINE_FRACTIONS = (0.38, 0.60, 0.80)
_SNAP = 0.05  # a point this close to a joint (as a fraction of its bone) is that joint


def _key(name: str) -> str:
    """Joint names compare case-insensitively and without a namespace prefix ("mixamorig:Hips")."""
    return name.rsplit(":", 1)[-1].lower()


def _sources(spec: JointSpec) -> tuple[tuple[str, float], ...]:
    return ((spec, 1.0),) if isinstance(spec, str) else tuple((str(n), float(w)) for n, w in spec)


def _missing(names: Sequence[str], joint_map: JointMap) -> list[str]:
    """Source joints that `joint_map` uses and `names` lacks."""
    have = {_key(n) for n in names}
    need = {src for spec in joint_map.values() for src, _ in _sources(spec)}
    return sorted(s for s in need if _key(s) not in have)


def how_to_map(names: Sequence[str]) -> str:
    """The part of a JointMapError that says what is needed, what was found and how to map it."""
    shown = ", ".join(names[:60]) + (f", ... ({len(names)} in all)" if len(names) > 60 else "")
    return (f"DNO Studio needs these 22 joints: {', '.join(JOINT_NAMES)}. The file has: {shown}. Give a map: "
            f"joint_map={{t2m name: your joint name, or [[name, weight], ...] for a point between joints}}, "
            f"or the path of a JSON file holding the same object, e.g. "
            f'{{"pelvis": "Hips", "left_wrist": "L_Hand", "spine3": [["Chest", 0.5], ["Neck", 0.5]], ...}}')


def detect_skeleton(names: Sequence[str]) -> str:
    """The name of the first built-in map (`MAPS`) whose source joints all appear in `names`."""
    for map_name, joint_map in MAPS.items():
        if not _missing(names, joint_map):
            return map_name
    known = "; ".join(f"{m} (missing {', '.join(_missing(names, jm)[:6])})" for m, jm in MAPS.items())
    raise JointMapError(f"the joints match no built-in skeleton map: {known}. {how_to_map(names)}")


def map_matrix(names: Sequence[str], joint_map: JointMap) -> np.ndarray:
    """(22, J) weights: t2m joints = W @ source joints. Raises JointMapError naming what is missing."""
    absent = [n for n in JOINT_NAMES if n not in joint_map]
    if absent:
        raise JointMapError(f"the joint map lacks the t2m joints {absent}. {how_to_map(names)}")
    index = {_key(n): j for j, n in enumerate(names)}
    missing = _missing(names, joint_map)
    if missing:
        raise JointMapError(f"the joint map refers to {missing}, which the skeleton does not have. {how_to_map(names)}")
    w = np.zeros((len(JOINT_NAMES), len(names)))
    for t, name in enumerate(JOINT_NAMES):
        for src, weight in _sources(joint_map[name]):
            w[t, index[_key(src)]] += weight
    if not np.allclose(w.sum(1), 1.0):
        bad = [JOINT_NAMES[t] for t in np.flatnonzero(~np.isclose(w.sum(1), 1.0))]
        raise JointMapError(f"the weights of {bad} in the joint map do not sum to 1")
    return w


def load_joint_map(path: str | Path) -> dict[str, JointSpec]:
    """A joint map from a JSON file {t2m name: "source name" | [["source name", weight], ...]}."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise JointMapError(f"{path}: cannot read the joint map ({e}); it is a JSON object "
                            f"{{t2m name: source joint name}}") from e
    if not isinstance(raw, dict):
        raise JointMapError(f"{path}: a joint map is a JSON object {{t2m name: source joint name}}")
    return {str(k): v if isinstance(v, str) else _sources(v) for k, v in raw.items()}


def _split(name: str) -> tuple[str | None, str]:
    """(side 'left' / 'right' / None, part) of a joint name: 'mixamorig:LeftForeArm' → ('left', 'forearm')."""
    base = re.sub(r"^(bip\d*|mixamorig\d*|def)[\s_.-]+", "", name.rsplit(":", 1)[-1], flags=re.I)  # Bip01 L Thigh
    words = [w.lower() for w in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", base)]
    words = [w for w in words if w not in _PREFIXES] or words
    side = None
    for i, w in enumerate(words):
        if w in ("left", "l", "right", "r"):
            side = "left" if w in ("left", "l") else "right"
            del words[i]
            break
    part = "".join(words)
    if side is None and len(part) > 3 and part[0] in "lr" and _known_part(part[1:]):  # ASF: lhumerus
        side, part = ("left" if part[0] == "l" else "right"), part[1:]
    return side, part


def _known_part(part: str) -> bool:
    return any(part in synonyms for _, synonyms in _SIDED_PARTS)


def _depths(parents: Sequence[int]) -> list[int]:
    depth: list[int] = []
    for p in parents:
        depth.append(0 if p < 0 else depth[p] + 1)
    return depth


def ancestors(j: int, parents: Sequence[int]) -> list[int]:
    """j, its parent, ... up to the root."""
    out = [j]
    while parents[out[-1]] >= 0:
        out.append(parents[out[-1]])
    return out


def _pick(candidates: dict[str, list[int]], synonyms: Sequence[str], used: set[int]) -> int | None:
    """The first free joint whose part is a synonym (shallowest first for equal names)."""
    for syn in synonyms:
        free = [j for j in candidates.get(syn, []) if j not in used]
        if free:
            return free[0]
    return None


def _sided_joints(names: Sequence[str], parents: Sequence[int]) -> dict[str, int]:
    """t2m sided joint name → source joint index, for the parts the names reveal."""
    order = sorted(range(len(names)), key=lambda j: _depths(parents)[j])
    by_side: dict[str, dict[str, list[int]]] = {"left": {}, "right": {}}
    for j in order:
        side, part = _split(names[j])
        if side:
            by_side[side].setdefault(part, []).append(j)
    found: dict[str, int] = {}
    for side, parts in by_side.items():
        used: set[int] = set()
        for t2m_part, synonyms in _SIDED_PARTS:
            j = _pick(parts, synonyms, used)
            if j is not None:
                found[f"{side}_{t2m_part}"] = j
                used.add(j)
    return found


def _central(names: Sequence[str], parents: Sequence[int], synonyms: Sequence[str], below: int | None,
             offsets: np.ndarray) -> int | None:
    """The shallowest unsided joint (below `below`, if given) whose part (digits dropped) is a synonym
    and which is not at its parent's place (a zero OFFSET)."""
    size = max(float(np.abs(offsets).max()), 1e-9)
    for syn in synonyms:
        for j in sorted(range(len(names)), key=lambda j: _depths(parents)[j]):
            side, part = _split(names[j])
            if side or re.sub(r"\d+$", "", part) != syn or (below is not None and below not in ancestors(j, parents)):
                continue
            if parents[j] < 0 or np.linalg.norm(offsets[j]) > 1e-6 * size:
                return j
    return None


def _spine_points(path: Sequence[int], offsets: np.ndarray, names: Sequence[str]) -> list[JointSpec]:
    """spine1..3 as weighted points along `path` (pelvis ... neck joint indices) by SPINE_FRACTIONS."""
    lengths = np.array([np.linalg.norm(offsets[j]) for j in path[1:]])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    if cum[-1] <= 0:
        raise JointMapError(f"the spine from {names[path[0]]!r} to {names[path[-1]]!r} has zero length")
    out: list[JointSpec] = []
    for frac in SPINE_FRACTIONS:
        at = frac * cum[-1]
        k = int(np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(path) - 2))
        w = float((at - cum[k]) / max(cum[k + 1] - cum[k], 1e-12))
        if min(w, 1.0 - w) < _SNAP:
            out.append(names[path[k + int(round(w))]])
        else:
            out.append(((names[path[k]], round(1.0 - w, 6)), (names[path[k + 1]], round(w, 6))))
    return out


def guess_joint_map(names: Sequence[str], parents: Sequence[int], offsets: np.ndarray) -> dict[str, JointSpec]:
    """A joint map from names alone (see the module docstring); JointMapError names what is missing."""
    found: dict[str, int] = _sided_joints(names, parents)
    neck = _central(names, parents, _NECK, None, offsets)
    head = _central(names, parents, _HEAD, neck, offsets)
    if neck is None and head is not None and parents[head] >= 0:
        neck = parents[head]
    below = [found[k] for k in ("left_hip", "right_hip") if k in found] + ([neck] if neck is not None else [])
    pelvis = _central(names, parents, _PELVIS, None, offsets)
    if len(below) == 3 and (pelvis is None or any(pelvis not in ancestors(j, parents) for j in below)):
        pelvis = _lowest_common_ancestor(below, parents)  # e.g. iClone: legs under Pelvis, spine under Hip
    for t2m, j in (("pelvis", pelvis), ("neck", neck), ("head", head)):
        if j is not None:
            found[t2m] = j
    absent = [n for n in JOINT_NAMES if n not in found and n not in ("spine1", "spine2", "spine3")]
    if absent:
        raise JointMapError(f"no joint was recognised as {', '.join(absent)}. {how_to_map(names)}")
    path = ancestors(found["neck"], parents)
    if found["pelvis"] not in path:
        raise JointMapError(f"the neck {names[found['neck']]!r} is not below the pelvis {names[found['pelvis']]!r}. "
                            f"{how_to_map(names)}")
    path = path[: path.index(found["pelvis"]) + 1][::-1]
    out: dict[str, JointSpec] = {t2m: names[j] for t2m, j in found.items()}
    out.update(zip(("spine1", "spine2", "spine3"), _spine_points(path, offsets, names), strict=True))
    _check_chains(out, names, parents)
    return {n: out[n] for n in JOINT_NAMES}


def _lowest_common_ancestor(joints: Sequence[int], parents: Sequence[int]) -> int:
    common = set(ancestors(joints[0], parents))
    for j in joints[1:]:
        common &= set(ancestors(j, parents))
    return max(common, key=lambda j: _depths(parents)[j])


def _check_chains(joint_map: Mapping[str, JointSpec], names: Sequence[str], parents: Sequence[int]) -> None:
    """Each limb joint must lie below the one before it (hip above knee above ankle ...)."""
    index = {n: j for j, n in enumerate(names)}
    for side in ("left", "right"):
        for chain in (("hip", "knee", "ankle", "foot"), ("collar", "shoulder", "elbow", "wrist")):
            js = [index[str(joint_map[f"{side}_{c}"])] for c in chain]
            for upper, lower, a, b in zip(chain, chain[1:], js, js[1:], strict=False):
                if a not in ancestors(b, parents)[1:]:
                    raise JointMapError(f"the {side} {lower} {names[b]!r} is not below the {side} {upper} "
                                        f"{names[a]!r}: the names fooled the heuristics. {how_to_map(names)}")


def resolve_joint_map(names: Sequence[str], parents: Sequence[int], offsets: np.ndarray,
                      joint_map: JointMap | str | Path | None = None) -> dict[str, JointSpec]:
    """The map for a skeleton: the one given (dict or JSON path), else a built-in one, else guessed."""
    if isinstance(joint_map, str | Path):
        joint_map = load_joint_map(joint_map)
    if joint_map is not None:
        map_matrix(names, joint_map)  # validates
        return dict(joint_map)
    try:
        return dict(MAPS[detect_skeleton(names)])
    except JointMapError:
        return guess_joint_map(names, parents, np.asarray(offsets, dtype=np.float64))
