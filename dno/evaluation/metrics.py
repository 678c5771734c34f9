"""Motion quality metrics that need no trained evaluator (numpy / scipy only).

Every function takes joints (N, F, 22, 3) or a single motion (F, 22, 3), in metres, Y up, 20 fps,
on the 22-joint t2m skeleton of `dno.motion.skeleton`.

- `foot_skating_ratio`: the DNO / GMD definition (see its docstring for the joints used).
- `jitter`: mean norm of the third finite difference × fps³ (m/s³).
- `mpjpe_cm`, `bone_length_error_cm`, `bone_length_std_cm`.
- `fid_k` / `fid_g`: Frechet distances between Gaussians fitted to per-window kinetic features
  (AIST++ / Bailando, 66 dims) and geometric Müller-style relational features (`dno.evaluation.relations`).
  Both sets are normalised by the *reference* set's mean and std first, as Bailando does.
- `nn_distance`: per-window distance to the nearest window of a reference set (copy detection).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg
from scipy.ndimage import uniform_filter1d

from dno.evaluation.relations import GEOMETRIC_NAMES as GEOMETRIC_NAMES
from dno.evaluation.relations import relation_fractions
from dno.motion.placement import ground_relative, heading, rotate_y
from dno.motion.skeleton import CM_PER_M, FPS, NUM_JOINTS, PARENTS

SKATE_HEIGHT = 0.05  # m: a foot below this in two consecutive frames is in contact
SKATE_SPEED = 0.5  # m/s: contact with horizontal speed (and its 5-frame average) above this skates
SKATE_WINDOW = 5  # frames of the moving average
TOE_JOINTS = ((10,), (11,))  # the DNO paper's foot points: left and right foot (toe) joints
TOES = [j for side in TOE_JOINTS for j in side]  # the toe joints, left then right
LOCOMOTION_SPEED = 1.0  # m/s: a transition whose root moves faster than this over the floor is locomotion
KINETIC_WINDOW = 2  # ± frames of the velocity / acceleration smoothing (AIST++ uses 2)


def as_batch(joints: np.ndarray, name: str = "joints") -> np.ndarray:
    """(F, 22, 3) or (N, F, 22, 3) → (N, F, 22, 3) float64; raises ValueError on other shapes."""
    a = np.asarray(joints, dtype=np.float64)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must be (N, F, {NUM_JOINTS}, 3) or (F, {NUM_JOINTS}, 3) in metres, "
                         f"got shape {np.shape(joints)}")
    return a


# --- foot skating, jitter, errors -------------------------------------------------------------

def _horizontal_speed(points: np.ndarray, fps: float) -> np.ndarray:
    """Speed over the floor (m/s) of points (N, F, ..., 3) over each transition → (N, F - 1, ...)."""
    return np.linalg.norm(np.diff(points[..., [0, 2]], axis=1), axis=-1) * fps


def foot_skating_frames(joints: np.ndarray, feet: tuple[tuple[int, ...], ...] = TOE_JOINTS,
                        fps: float = FPS) -> np.ndarray:
    """Skating flags (N, F - 1) of the transitions t → t + 1 of joints (N, F, 22, 3).

    A foot point skates at t when its height (above y = 0, the floor) is below 5 cm at t and t + 1,
    its horizontal speed over t → t + 1 exceeds 0.5 m/s, and so does that speed's centred 5-frame
    moving average (zero-padded at the ends, as the DNO / GMD evaluation does). `feet` groups the
    points per side; a transition skates when any point of either foot does. The default uses the
    toe ("foot") joints 10 and 11 only, as the DNO paper's code does; the ankles (7, 8) sit about
    8 cm up when the foot is flat, so `((7, 10), (8, 11))` changes the figure little.
    """
    x = as_batch(joints)
    points = [j for side in feet for j in side]
    p = x[:, :, points]  # (N, F, P, 3)
    speed = _horizontal_speed(p, fps)  # (N, F-1, P)
    average = uniform_filter1d(speed, size=SKATE_WINDOW, axis=1, mode="constant")
    low = p[..., 1] < SKATE_HEIGHT
    contact = low[:, :-1] & low[:, 1:]
    skating = contact & (speed > SKATE_SPEED) & (average > SKATE_SPEED)  # (N, F-1, P)
    return skating.any(axis=-1)


def foot_skating_ratio(joints: np.ndarray, feet: tuple[tuple[int, ...], ...] = TOE_JOINTS) -> float:
    """Fraction of transitions, over all motions of (N, F, 22, 3), in which either foot skates."""
    return float(foot_skating_frames(joints, feet).mean())


def locomotion_figures(joints: np.ndarray, fps: float = FPS) -> dict[str, float]:
    """How the feet carry the body where it travels, over the transitions of joints (N, F, 22, 3).

    locomotion: the fraction of transitions whose root (pelvis) moves faster than LOCOMOTION_SPEED
    over the floor. Over those transitions: locomotion_skating, their foot skating ratio, and
    planted_toe_speed, the mean horizontal speed (m/s) of the slower toe. A walk or a run always has
    a foot nearly still on the floor (real walking: a few cm/s); a walk that glides moves both feet
    at about the root's speed. NaN when no transition travels.
    """
    x = as_batch(joints)
    root = _horizontal_speed(x[:, :, 0], fps)  # (N, F-1)
    moving = root > LOCOMOTION_SPEED
    if not moving.any():
        return {"locomotion": 0.0, "locomotion_skating": float("nan"), "planted_toe_speed": float("nan")}
    speed = _horizontal_speed(x[:, :, TOES], fps)  # (N, F-1, 2)
    skating = foot_skating_frames(x, fps=fps)
    return {"locomotion": float(moving.mean()), "locomotion_skating": float(skating[moving].mean()),
            "planted_toe_speed": float(speed.min(-1)[moving].mean())}


def jitter(joints: np.ndarray, fps: float = FPS) -> float:
    """Mean over motions, frames and joints of |third finite difference| × fps³ (m/s³).

    joints (N, F, 22, 3) with F >= 4.
    """
    x = as_batch(joints)
    if x.shape[1] < 4:
        raise ValueError(f"jitter needs at least 4 frames, got {x.shape[1]}")
    return float(np.linalg.norm(np.diff(x, n=3, axis=1), axis=-1).mean() * fps**3)


def mpjpe_cm(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean per-joint position error (cm) of pred vs target, both (N, F, 22, 3) or (F, 22, 3).

    mask: optional boolean (F, 22) or (N, F, 22) of the joints to count (e.g. the observed ones).
    """
    p, t = as_batch(pred, "pred"), as_batch(target, "target")
    if p.shape != t.shape:
        raise ValueError(f"pred {p.shape} and target {t.shape} must have the same shape")
    err = np.linalg.norm(p - t, axis=-1)  # (N, F, 22)
    if mask is None:
        return float(err.mean() * CM_PER_M)
    m = np.broadcast_to(np.asarray(mask, dtype=bool), err.shape)
    if not m.any():
        raise ValueError("mask selects no joint; pass mask=None to use all joints")
    return float(err[m].mean() * CM_PER_M)


def content_displacement_cm(edited: np.ndarray, original: np.ndarray, edit_frames, margin: int) -> tuple[float, float]:
    """How much an edit changed the motion away from it: (mean ground-relative joint displacement, mean
    pelvis xz displacement) in cm of edited against original, both (N, F, 22, 3) or (F, 22, 3), over the
    frames more than `margin` from every edited frame (dno.optim.criteria.CONTENT_MARGIN)."""
    e, o = as_batch(edited, "edited"), as_batch(original, "original")
    far = np.abs(np.arange(e.shape[1])[:, None] - np.asarray(edit_frames)[None]).min(1) > margin
    pose = np.linalg.norm(ground_relative(e)[:, far] - ground_relative(o)[:, far], axis=-1).mean()
    root = np.linalg.norm((e[:, far, 0] - o[:, far, 0])[..., [0, 2]], axis=-1).mean()
    return float(pose * CM_PER_M), float(root * CM_PER_M)


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Bone lengths (N, F, 21) in metres: |joint j - parent(j)| for j = 1..21."""
    x = as_batch(joints)
    return np.linalg.norm(x[:, :, 1:] - x[:, :, list(PARENTS[1:])], axis=-1)


def bone_length_error_cm(joints: np.ndarray, reference: np.ndarray) -> float:
    """Mean |bone length - reference length| (cm) over motions, frames and the 21 bones.

    reference: joints of the same shape as `joints`, or rest lengths (21,) in metres (bone of
    joint j at index j - 1), e.g. `Skeleton.bone_lengths[1:]`.
    """
    lengths = bone_lengths(joints)
    ref = np.asarray(reference, dtype=np.float64)
    if ref.shape != (NUM_JOINTS - 1,):
        ref = bone_lengths(ref)
        if ref.shape != lengths.shape:
            raise ValueError(f"reference must be (21,) lengths or joints like `joints`, got {np.shape(reference)}")
    return float(np.abs(lengths - ref).mean() * CM_PER_M)


def bone_length_std_cm(joints: np.ndarray) -> float:
    """Std over frames of each bone's length (cm), averaged over the 21 bones and the N motions."""
    return float(bone_lengths(joints).std(axis=1).mean() * CM_PER_M)


# --- kinetic features (AIST++ / Bailando FID_k) -----------------------------------------------

def _window_mean(a: np.ndarray, half: int) -> np.ndarray:
    """Centred moving average along axis 1 over ±half samples, truncated at the ends."""
    c = np.cumsum(np.pad(a, [(0, 0), (1, 0)] + [(0, 0)] * (a.ndim - 2)), axis=1)
    n = a.shape[1]
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    shape = (1, n) + (1,) * (a.ndim - 2)
    return (c[:, hi] - c[:, lo]) / (hi - lo).reshape(shape)


def kinetic_features(joints: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Per-window kinetic features (N, 66) of joints (N, F, 22, 3), F >= 3.

    For each joint j (in order) three values: mean horizontal kinetic energy 0.5 |v_xz|²,
    mean vertical kinetic energy 0.5 v_y² (per unit mass, J/kg) and mean energy expenditure |a|
    (m/s²), where v and a are finite differences smoothed over ±2 samples as in AIST++.
    """
    x = as_batch(joints)
    if x.shape[1] < 3:
        raise ValueError(f"kinetic features need at least 3 frames, got {x.shape[1]}")
    v = _window_mean(np.diff(x, axis=1) * fps, KINETIC_WINDOW)  # (N, F-1, 22, 3)
    a = _window_mean(np.diff(x, n=2, axis=1) * fps**2, KINETIC_WINDOW)  # (N, F-2, 22, 3)
    horizontal = 0.5 * (v[..., 0] ** 2 + v[..., 2] ** 2).mean(axis=1)  # (N, 22)
    vertical = 0.5 * (v[..., 1] ** 2).mean(axis=1)
    expenditure = np.linalg.norm(a, axis=-1).mean(axis=1)
    return np.stack([horizontal, vertical, expenditure], axis=-1).reshape(len(x), -1)


def geometric_features(joints: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Per-window geometric features (N, len(RELATIONS)) of joints (N, F, 22, 3), F >= 2: the
    fraction of frames 1..F-1 in which each relation of `dno.evaluation.relations.RELATIONS` holds."""
    x = as_batch(joints)
    if x.shape[1] < 2:
        raise ValueError(f"geometric features need at least 2 frames, got {x.shape[1]}")
    return relation_fractions(x, fps)


# --- Frechet distance -------------------------------------------------------------------------

def frechet_from_stats(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray,
                       eps: float = 1e-6) -> float:
    """Frechet distance |mu1 - mu2|² + tr(S1 + S2 - 2 (S1 S2)^½) of two Gaussians (D,), (D, D).

    eps is added to both diagonals so that rank-deficient covariances (fewer windows than
    dimensions, constant features) keep a finite square root; tiny imaginary parts of the
    matrix square root (round-off) are dropped, large ones raise a warning.
    """
    mu1, mu2 = np.atleast_1d(mu1).astype(np.float64), np.atleast_1d(mu2).astype(np.float64)
    s1, s2 = np.atleast_2d(sigma1).astype(np.float64), np.atleast_2d(sigma2).astype(np.float64)
    if not (mu1.shape == mu2.shape and s1.shape == s2.shape == mu1.shape * 2):
        raise ValueError(f"mismatched Gaussians: means {mu1.shape}, {mu2.shape}; covariances {s1.shape}, {s2.shape}")
    offset = np.eye(len(mu1)) * eps
    s1, s2 = s1 + offset, s2 + offset
    covmean = linalg.sqrtm(s1 @ s2)
    if not np.isfinite(covmean).all():
        raise FloatingPointError("the covariance product has no finite square root; check the features for NaN/inf")
    if np.iscomplexobj(covmean):
        imag = np.abs(covmean.imag).max()
        if imag > 1e-3 * max(1.0, np.abs(covmean.real).max()):
            warnings.warn(f"sqrtm of the covariance product has imaginary part {imag:.3g}; using the real part",
                          RuntimeWarning, stacklevel=2)
        covmean = covmean.real
    diff = mu1 - mu2
    return float(max(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean), 0.0))


def frechet_distance(a: np.ndarray, b: np.ndarray, eps: float = 1e-6) -> float:
    """Frechet distance between Gaussians fitted to feature sets a (N, D) and b (M, D), N, M >= 2."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or min(len(a), len(b)) < 2:
        raise ValueError(f"features must be (N>=2, D) and (M>=2, D), got {a.shape} and {b.shape}")
    return frechet_from_stats(a.mean(0), np.cov(a, rowvar=False), b.mean(0), np.cov(b, rowvar=False), eps)


def normalise_by(reference: np.ndarray, *features: np.ndarray, stats: np.ndarray | None = None) -> list[np.ndarray]:
    """Standardise feature sets (N_i, D) by the mean and std of `stats` (K, D), by default the
    reference set (M, D) as Bailando does; dimensions that are constant there (std < 1e-8) are
    centred but not scaled."""
    base = np.asarray(reference if stats is None else stats, dtype=np.float64)
    mean, std = base.mean(0), base.std(0)
    std = np.where(std < 1e-8, 1.0, std)
    return [(np.asarray(f, dtype=np.float64) - mean) / std for f in (reference, *features)]


def fid(samples: np.ndarray, reference: np.ndarray, stats: np.ndarray | None = None) -> float:
    """FID of sample features (N, D) against reference features (M, D), both normalised by the
    statistics of `stats` (K, D) — by default the reference's own.

    Kinetic energies are heavy-tailed: normalising by a small reference set's std inflates
    distances of any set that holds rarer, faster windows. Benchmarks that compare several sets
    with one reference pass one fixed, large `stats` set so every figure is in the same units.
    """
    ref, smp = normalise_by(reference, samples, stats=stats)
    return frechet_distance(smp, ref)


def fid_k(samples: np.ndarray, reference: np.ndarray) -> float:
    """FID on kinetic features of sample windows (N, F, 22, 3) against reference windows (M, F', 22, 3)."""
    return fid(kinetic_features(samples), kinetic_features(reference))


def fid_g(samples: np.ndarray, reference: np.ndarray) -> float:
    """FID on geometric features of sample windows (N, F, 22, 3) against reference windows (M, F', 22, 3)."""
    return fid(geometric_features(samples), geometric_features(reference))


# --- nearest-neighbour distance ---------------------------------------------------------------

def canonical_windows(joints: np.ndarray) -> np.ndarray:
    """Windows (N, F, 22, 3) turned about Y so frame 0 faces +Z, with every frame's pelvis moved
    to x = z = 0 (heights kept): the root-relative, facing-canonical pose sequence."""
    x = as_batch(joints)
    yaw = heading(x[:, 0], sigma=0.0)  # (N,) frame 0's own facing of each window
    return rotate_y(ground_relative(x), -yaw[:, None, None])


def nn_distance(samples: np.ndarray, reference: np.ndarray, candidates: int = 32,
                chunk: int = 256) -> np.ndarray:
    """Distance (N,) in metres from each sample window to its nearest reference window.

    samples (N, F, 22, 3) and reference (M, F, 22, 3), the same F. The distance is the mean
    per-joint, per-frame Euclidean distance after `canonical_windows`. The `candidates` nearest
    references by flattened L2 distance (one matrix product) are searched exactly; the result is
    exact whenever the true nearest window is among them.
    """
    a = canonical_windows(samples).astype(np.float32)
    b = canonical_windows(reference).astype(np.float32)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"samples have {a.shape[1]} frames, reference {b.shape[1]}; cut both to one length")
    fa, fb = a.reshape(len(a), -1), b.reshape(len(b), -1)
    nb = (fb * fb).sum(1)
    k = min(candidates, len(b))
    out = np.empty(len(a))
    for lo in range(0, len(a), chunk):
        part = fa[lo : lo + chunk]
        d2 = nb[None] - 2.0 * part @ fb.T  # |a|² is constant per row, so it does not change the order
        idx = np.argpartition(d2, k - 1, axis=1)[:, :k]  # (n, k)
        exact = np.linalg.norm(a[lo : lo + chunk, None] - b[idx], axis=-1).mean(axis=(2, 3))  # (n, k)
        out[lo : lo + chunk] = exact.min(axis=1)
    return out
