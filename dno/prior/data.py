"""The training set: Bandai takes → canonical joints → HumanML3D features, split, cached, windowed.

`python -m dno.prior.data --build [--data DIR]` parses every take once, derives the canonical skeleton
from the training takes (assets/skeleton.json), and writes a cache outside git (cache/). Takes are
kept whole in the cache; windows of 40-196 frames are cut at training time, so short takes count.
Mirrored copies (left/right swapped) double the data.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import re
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.motion.representation import SLICES, joints_to_features, mirror_joints
from dno.motion.skeleton import JOINT_NAMES, Skeleton, derive_offsets, to_canonical

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "mocap" / "bandai"
CACHE_DIR = ROOT / "cache"
CACHE = CACHE_DIR / "bandai_v1.npz"
MIN_FRAMES, MAX_FRAMES = 40, 196
VAL_EVERY = 8  # one take in 8 of each content goes to validation
_NAME = re.compile(r"dataset-(\d)_(.+?)_([a-z-]+)_(\d+)\.bvh(\.gz)?$")


def parse_name(path: Path) -> tuple[str, str, str]:
    """(content, style, take id) from a Bandai file name, e.g. dataset-1_walk_happy_001.bvh.gz."""
    m = _NAME.match(path.name)
    if not m:
        return ("unknown", "unknown", path.stem)
    return m.group(2), m.group(3), f"{m.group(1)}_{m.group(4)}"


def _rank(path: Path) -> str:
    return hashlib.sha1(path.name.encode()).hexdigest()


def split_files(paths: list[Path]) -> dict[str, list[Path]]:
    """Deterministic split by take, stratified by content: within each content, one take in
    VAL_EVERY (ordered by a hash of the file name) is held out for validation."""
    by_content: dict[str, list[Path]] = defaultdict(list)
    for p in paths:
        by_content[parse_name(p)[0]].append(p)
    out: dict[str, list[Path]] = {"train": [], "val": []}
    for content in sorted(by_content):
        ranked = sorted(by_content[content], key=_rank)
        for i, p in enumerate(ranked):
            out["val" if i % VAL_EVERY == VAL_EVERY // 2 else "train"].append(p)
    return {k: sorted(v) for k, v in out.items()}


TAKE_PATTERNS = ("*.bvh", "*.bvh.gz", "*.amc", "*.amc.gz")  # what `dno.motion.take.read_take` reads


def list_takes(data_dir: Path = DEFAULT_DATA, recursive: bool = False) -> list[Path]:
    """The takes (.bvh, .bvh.gz, .amc, .amc.gz) of data_dir (and its subfolders when recursive), sorted."""
    glob = data_dir.rglob if recursive else data_dir.glob
    paths = sorted(p for pattern in TAKE_PATTERNS for p in glob(pattern))
    if not paths:
        raise FileNotFoundError(f"no .bvh, .bvh.gz, .amc or .amc.gz files in {data_dir}; pass --data DIR")
    return paths


def named(path: Path, globs: list[str] | tuple[str, ...]) -> bool:
    """Whether the take's file name matches one of the globs (e.g. a person's takes: "007_*", "HDM_tr_*")."""
    return any(fnmatch.fnmatch(path.name, g) for g in globs)


def list_held_out(dirs: list[Path], takes: list[str] | tuple[str, ...] = ()) -> list[Path]:
    """Every take of each folder of `dirs` (subfolders included): a held-out set, not split; with `takes`,
    only those whose file name matches one of these globs (e.g. the people a fine-tune left out)."""
    paths = [p for d in dirs for p in list_takes(d, recursive=True)]
    if not takes:
        return paths
    kept = [p for p in paths if named(p, takes)]
    if not kept:
        raise FileNotFoundError(f"no take of {', '.join(map(str, dirs))} matches {' '.join(takes)}")
    return kept


def train_val_takes(data_dir: Path, held_out: list[Path] | None = None,
                    takes: tuple[str, ...] = ()) -> tuple[list[Path], list[Path], str]:
    """(training takes, validation takes, where the validation takes come from) of data_dir's split
    (`split_files`, subfolders included); with held_out, every take of those folders (`list_held_out`) is
    the validation set instead (only those matching the globs `takes`, if any), data_dir's training takes
    still the training set."""
    split = split_files(list_takes(data_dir, recursive=True))
    if held_out:
        return split["train"], list_held_out(held_out, takes), ", ".join(map(str, held_out))
    return split["train"], split["val"], str(data_dir)


def take_motion(path: Path) -> np.ndarray:
    """Joints (F, 22, 3) float32 of a take at 20 fps, floor at 0, frame 0 facing +Z; not yet canonical.
    Any take `read_take` reads (Bandai or CMU BVH, HDM05 ASF/AMC), mapped by its built-in or guessed
    joint map (`collars_apart`), turned Y up (the same joints as `load_motion` on a Bandai file, to
    float rounding)."""
    from dno.motion.take import read_take, take_joints

    take = read_take(path)
    return canonicalize(take_joints(take, joint_map=collars_apart(take)))


def collars_apart(take) -> dict:
    """The joint map of a `dno.motion.take.Take`, each collar put halfway out to its shoulder when both
    collars sit on one point: an ASF clavicle starts at the thorax, so a guessed HDM05 map has them on
    the spine, where the canonical skeleton's IK (`to_canonical`) cannot tell left from right (NaN).
    `dno.motion.joint_map.CMU_MAP` does the same for cgspeed BVH."""
    from dno.motion.joint_map import map_matrix, resolve_joint_map
    from dno.motion.take import rest_positions

    mapping = resolve_joint_map(take.names, take.parents, take.offsets)
    rest = map_matrix(take.names, mapping) @ rest_positions(take.offsets, take.parents)  # (22, 3)
    left, right = (JOINT_NAMES.index(f"{side}_collar") for side in ("left", "right"))
    width = np.linalg.norm(rest[JOINT_NAMES.index("left_shoulder")] - rest[JOINT_NAMES.index("right_shoulder")])
    if np.linalg.norm(rest[left] - rest[right]) > 0.05 * width:
        return mapping
    for side in ("left", "right"):
        collar, shoulder = mapping[f"{side}_collar"], mapping[f"{side}_shoulder"]
        if isinstance(collar, str) and isinstance(shoulder, str):
            mapping[f"{side}_collar"] = ((collar, 0.5), (shoulder, 0.5))
    return mapping


def load_raw(paths: list[Path]) -> list[np.ndarray]:
    """`take_motion` of each take: joints (F, 22, 3) at 20 fps, floor at 0, facing +Z; not yet canonical."""
    from tqdm import tqdm

    return [take_motion(p) for p in tqdm(paths, desc="read takes", unit="take")]


REFLOOR_M = 0.01  # a retargeted take whose lowest joint left the floor by more than this is put back on it


def on_the_floor(joints: np.ndarray) -> np.ndarray:
    """A take (F, 22, 3) retargeted onto the canonical bone lengths (`to_canonical`, which keeps the
    pelvis where it was) with its lowest joint back at y = 0: an actor whose legs are longer than the
    canonical skeleton's (CMU, HDM05: 7-20 cm) would float. Within REFLOOR_M (Bandai: under 1 mm) the
    take is left as it is, bit for bit, so windows cached before stay valid."""
    lowest = float(joints[..., 1].min())
    if abs(lowest) <= REFLOOR_M:
        return joints
    return joints - np.array([0.0, lowest, 0.0], dtype=joints.dtype)


def windows_from_files(paths: list[Path], frames: int, stride: int) -> np.ndarray:
    """Real windows (N, frames, 22, 3) float32 on the canonical skeleton, each re-canonicalised
    (frame 0 at the origin facing +Z, floor of the take at 0). Takes shorter than `frames` give none."""
    offsets = Skeleton.load().offsets
    out = []
    for joints in load_raw(paths):
        joints = on_the_floor(to_canonical(joints, offsets))
        for s in range(0, len(joints) - frames + 1, stride):
            out.append(canonicalize(joints[s : s + frames], floor=False, sigma=HEADING_SIGMA))
    if not out:
        raise ValueError(f"no take in {len(paths)} files has {frames} frames")
    return np.stack(out).astype(np.float32)


def _windows_key(paths: list[Path], frames: int, stride: int) -> str:
    """A hash of the window sizes, the canonical skeleton and each file's name, size and time."""
    h = hashlib.sha1(f"{frames}/{stride}".encode())
    skeleton = ROOT / "assets" / "skeleton.json"
    if skeleton.exists():
        h.update(skeleton.read_bytes())
    for p in paths:
        h.update(f"{p.name}:{p.stat().st_size}:{p.stat().st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def cached_windows(paths: list[Path], frames: int, stride: int, cache_dir: Path = CACHE_DIR) -> np.ndarray:
    """`windows_from_files`, memoised on disk (keyed by the files, the skeleton and the sizes): the
    benchmarks' and the evaluation's real windows (N, frames, 22, 3)."""
    path = cache_dir / f"bench_windows_{_windows_key(paths, frames, stride)}.npy"
    if path.exists():
        return np.load(path)
    windows = windows_from_files(paths, frames, stride)
    cache_dir.mkdir(parents=True, exist_ok=True)
    np.save(path, windows)
    return windows


@dataclass(frozen=True)
class Takes:
    """Features of whole takes. features: list of (F_i, 263); content/style label indices (1-based)."""

    features: list[np.ndarray]
    offsets: np.ndarray  # (22, 3) the canonical skeleton the features were made on
    content: np.ndarray
    style: np.ndarray
    names: list[str]
    content_names: list[str]
    style_names: list[str]

    def lengths(self) -> np.ndarray:
        return np.array([len(f) for f in self.features])

    @property
    def studio(self) -> np.ndarray:
        """The studio label of each take (N,): 1 for Bandai's own takes (named dataset-*), 2 for any other's."""
        return np.array([1 if n.startswith("dataset-") else 2 for n in self.names], dtype=np.int64)

    def _check_contents(self, contents) -> None:
        """A ValueError naming the labels in `contents` that are not this data's, and the ones to choose from."""
        unknown = sorted(set(contents) - set(self.content_names))
        if unknown:
            raise ValueError(f"unknown content {', '.join(unknown)}; choose from: {', '.join(self.content_names)}")

    def _at(self, idx: list[int]) -> Takes:
        """The takes at indices idx (in that order, repeats allowed), sharing their arrays."""
        return replace(self, features=[self.features[i] for i in idx], content=self.content[idx],
                       style=self.style[idx], names=[self.names[i] for i in idx])

    def only(self, contents: list[str]) -> Takes:
        """The takes whose content label is one of `contents` (e.g. a walking-only specialist's data)."""
        self._check_contents(contents)
        keep = [i for i, c in enumerate(self.content) if self.content_names[c - 1] in contents]
        return self._at(keep)

    def repeated(self, repeats: dict[str, int]) -> Takes:
        """The takes with every take of content c listed repeats[c] times (>= 1), so that `WindowSampler` draws
        its windows that many times as often (the arrays are shared, not copied)."""
        self._check_contents(repeats)
        if any(k < 1 for k in repeats.values()):
            raise ValueError(f"a content's repeat count must be >= 1, got {repeats}")
        idx = [i for i, c in enumerate(self.content) for _ in range(repeats.get(self.content_names[c - 1], 1))]
        return self._at(idx)


def build_cache(data_dir: Path = DEFAULT_DATA, cache: Path = CACHE) -> None:
    """Parse all takes, derive the canonical skeleton from training takes, write features."""
    split = split_files(list_takes(data_dir))
    paths = split["train"] + split["val"]
    raw = load_raw(paths)
    n_train = len(split["train"])
    offsets = derive_offsets(np.concatenate(raw[:n_train])[::4])
    Skeleton(offsets).save()
    contents = sorted({parse_name(p)[0] for p in paths})
    styles = sorted({parse_name(p)[1] for p in paths})
    feats, meta = [], []
    for i, (p, joints) in enumerate(zip(paths, raw, strict=True)):
        content, style, _ = parse_name(p)
        canon = to_canonical(joints, offsets)
        for j in (canon, mirror_joints(canon)):
            feats.append(joints_to_features(j, offsets))
            meta.append((i < n_train, contents.index(content) + 1, styles.index(style) + 1, p.name))
    write_cache(cache, feats, meta, contents, styles, offsets)
    print(f"cached {len(meta)} sequences ({n_train} train takes, {len(paths) - n_train} val) to {cache}")


def extend_cache(extra: list[Path], hold_out: list[str], cache: Path, base: Path = CACHE, repeat: int = 1,
                 label: str = "") -> None:
    """The base cache plus the takes of other studios' folders `extra` as training takes, unlabelled (content
    and style 0, the labels' dropped class, which classifier-free dropout gives only a tenth of the labelled
    takes: they then outweigh those in the unconditional model), or with `label` a content label of their
    own and a style label of that name (a takes' style 0 trains the dropped-style token, which every unlabelled
    sample uses), so they reach the unconditional model at their share; on the base's canonical skeleton,
    floor put back (`on_the_floor`), mirrored; takes whose name matches a glob of `hold_out` (e.g. a person: "007_*",
    "HDM_tr_*") stay out, for a held-out evaluation of people the prior never saw. Each extra take is
    written `repeat` times, so a few minutes of them weigh more beside hours of Bandai in the batches."""
    z = np.load(base)
    offsets = z["offsets"]
    n = sum(1 for k in z.files if k.startswith("f") and k[1:].isdigit())
    feats = [z[f"f{i}"] for i in range(n)]
    meta = [(bool(z["is_train"][i]), int(z["content"][i]), int(z["style"][i]), str(z["names"][i])) for i in range(n)]
    paths = [p for p in list_held_out(extra) if not named(p, hold_out)]
    content_names, style_names = list(map(str, z["content_names"])), list(map(str, z["style_names"]))
    if label:
        if label in content_names or label in style_names:
            raise ValueError(f"'{label}' is already one of the base's labels; give the extra takes a new one")
        content_names.append(label)
        style_names.append(label)
    content, style = (len(content_names), len(style_names)) if label else (0, 0)
    for p, joints in zip(paths, load_raw(paths), strict=True):
        canon = on_the_floor(to_canonical(joints, offsets))
        for j in (canon, mirror_joints(canon)):
            f = joints_to_features(j, offsets)
            feats += [f] * repeat
            meta += [(True, content, style, p.name)] * repeat
    write_cache(cache, feats, meta, content_names, style_names, offsets)
    print(f"cached {len(meta)} sequences: {base.name}'s {n} and {len(paths)} takes of {', '.join(map(str, extra))} "
          f"(mirrored, x{repeat}, {repr(label) if label else 'unlabelled'}; held out: {', '.join(hold_out) or 'none'}) "
          f"to {cache}")


def write_cache(cache: Path, features: list[np.ndarray], meta: list[tuple[bool, int, int, str]],
                content_names: list[str], style_names: list[str], offsets: np.ndarray) -> None:
    """Write takes' features (F_i, 263) with (is_train, content, style, name) per take."""
    cache.parent.mkdir(parents=True, exist_ok=True)
    cols = list(zip(*meta, strict=True))
    np.savez(cache, **{f"f{i}": f for i, f in enumerate(features)}, is_train=np.array(cols[0]),
             content=np.array(cols[1]), style=np.array(cols[2]), names=np.array(cols[3]),
             content_names=np.array(content_names), style_names=np.array(style_names), offsets=offsets)


def pad_short(features: np.ndarray, min_frames: int = MIN_FRAMES) -> np.ndarray:
    """Hold the first and last pose of a take shorter than min_frames (F, 263) so it yields
    windows: the held frames repeat the edge pose with zero velocities (standing still)."""
    missing = min_frames - len(features)
    if missing <= 0:
        return features
    still = features[[0, -1]].copy()
    for name in ("root_rot_vel", "root_lin_vel", "local_vel"):
        still[:, SLICES[name]] = 0.0
    before, after = missing // 2, missing - missing // 2
    return np.concatenate([np.repeat(still[:1], before, 0), features, np.repeat(still[1:], after, 0)])


def load_takes(split: str, cache: Path = CACHE) -> Takes:
    """The cached takes of 'train' or 'val' (mirrored copies included); short takes padded."""
    if not cache.exists():
        raise FileNotFoundError(f"{cache} is missing; run `python -m dno.prior.data --build` first")
    z = np.load(cache)
    keep = np.flatnonzero(z["is_train"] == (split == "train"))
    offsets = z["offsets"] if "offsets" in z else Skeleton.load().offsets
    return Takes([pad_short(z[f"f{i}"]) for i in keep], offsets, z["content"][keep], z["style"][keep],
                 [str(n) for n in z["names"][keep]], list(map(str, z["content_names"])),
                 list(map(str, z["style_names"])))


class WindowSampler:
    """Random batches of equal-length windows. A batch draws one length L in [40, 196] (capped by
    the longest take), then windows from takes of at least L frames, weighted by their count."""

    def __init__(self, takes: Takes, seed: int = 0, min_frames: int = MIN_FRAMES, max_frames: int = MAX_FRAMES):
        self.takes = takes
        self.lengths = takes.lengths()
        self.rng = np.random.default_rng(seed)
        self.min_frames = min(min_frames, int(self.lengths.max()))
        self.max_frames = min(max_frames, int(self.lengths.max()))

    def batch(self, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(features (size, L, 263), content (size,), style (size,))."""
        feats, idx = self.draw(size)
        return feats, self.takes.content[idx], self.takes.style[idx]

    def draw(self, size: int) -> tuple[np.ndarray, np.ndarray]:
        """(features (size, L, 263), the takes they come from (size,))."""
        length = int(self.rng.integers(self.min_frames, self.max_frames + 1))
        return draw_windows(self.takes.features, self.lengths, size, length, self.rng)


def draw_windows(features: list[np.ndarray], lengths: np.ndarray, size: int, length: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """size windows of `length` frames (size, length, 263) from takes of at least that many frames (their
    features, lengths (N,)), each take weighted by its count of windows, and the takes drawn (size,)."""
    weight = np.clip(lengths - length + 1, 0, None).astype(np.float64)
    idx = rng.choice(len(weight), size=size, p=weight / weight.sum())
    starts = [int(rng.integers(0, lengths[i] - length + 1)) for i in idx]
    return np.stack([features[i][s : s + length] for i, s in zip(idx, starts, strict=True)]), idx


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Build the preprocessed Bandai cache (outside git), or extend it.")
    ap.add_argument("--build", action="store_true", help="parse all takes and write the cache")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--extend", type=Path, nargs="+", default=None, metavar="DIR",
                    help="write --cache as the Bandai cache plus these folders' takes (extend_cache)")
    ap.add_argument("--hold-out", nargs="*", default=[], metavar="GLOB",
                    help="with --extend: take names kept out (e.g. '007_*' 'HDM_tr_*')")
    ap.add_argument("--repeat", type=int, default=1, help="with --extend: copies of each extra take")
    ap.add_argument("--label", default="", help="with --extend: a content and style label of the extra takes' own "
                    "(default: unlabelled, which only the unconditional model learns from)")
    args = ap.parse_args(argv)
    if args.extend:
        extend_cache(args.extend, args.hold_out, args.cache, repeat=args.repeat, label=args.label)
    elif args.build:
        build_cache(args.data, args.cache)
    else:
        takes = load_takes("train", args.cache)
        lens = takes.lengths()
        print(f"{len(lens)} train sequences, frames min {lens.min()} median {np.median(lens)} max {lens.max()}")


if __name__ == "__main__":
    main()
