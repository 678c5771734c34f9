"""Criteria: what DNO minimises. Each is a frozen dataclass with a pure `loss` → one value per sample.

    loss(joints (B, F, 22, 3) metres, features (B, F, 263) normalised) -> (B,)

Position terms are mean squared distances in m² (so a tolerance of 0.02**2 means 2 cm RMS),
times `weight`. Criteria add up (`a + b` is a `Sum`) and round-trip through JSON with a type tag:
`Criterion.from_json(c.to_json())`. Reference arrays (targets, masks, reference motions) are
numpy; a leading batch axis is optional and broadcasts over the batch.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
import torch

from dno.motion.placement import ground_relative
from dno.motion.representation import FEATURE_DIM
from dno.motion.skeleton import FPS, NUM_JOINTS

REGISTRY: dict[str, type[Criterion]] = {}
AXES = {"xz": (0, 2), "xyz": (0, 1, 2), "xy": (0, 1), "y": (1,)}
CONTENT_MARGIN = 20  # frames: an edit's content is judged (and held) farther than this from its frames


def _t(a: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(a, dtype=like.dtype, device=like.device)  # a copy: the arrays are read-only


def _array(value, dtype=np.float32) -> np.ndarray:
    a = np.array(value, dtype=dtype)  # a copy, so later changes to the caller's array do not leak in
    a.setflags(write=False)
    return a


def _check_joints(joints: torch.Tensor) -> None:
    if joints.dim() != 4 or joints.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (B, F, {NUM_JOINTS}, 3), got {tuple(joints.shape)}")


def _encode(value: Any) -> Any:
    if isinstance(value, Criterion):
        return value.to_dict()
    if isinstance(value, np.ndarray):
        return {"shape": list(value.shape), "dtype": str(value.dtype), "data": value.ravel().tolist()}
    if isinstance(value, tuple):
        return [_encode(v) for v in value]
    return value


def _decode(value: Any) -> Any:
    if isinstance(value, dict) and "type" in value:
        return Criterion.from_json(value)
    if isinstance(value, dict) and "shape" in value:
        return np.asarray(value["data"], dtype=value["dtype"]).reshape(value["shape"])
    if isinstance(value, list):
        return tuple(_decode(v) for v in value)
    return value


@dataclass(frozen=True, eq=False)
class Criterion:
    """Base class: composition by `+`, JSON by field introspection (arrays as shape + data)."""

    tag: ClassVar[str] = ""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls.tag = cls.__name__
        REGISTRY[cls.tag] = cls

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def __add__(self, other: Criterion) -> Sum:
        left = self.terms if isinstance(self, Sum) else (self,)
        right = other.terms if isinstance(other, Sum) else (other,)
        return Sum(left + right)

    def to_dict(self) -> dict:
        return {"type": self.tag, **{f.name: _encode(getattr(self, f.name)) for f in fields(self)}}

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @staticmethod
    def from_json(data: str | dict) -> Criterion:
        """A criterion from `to_json()` text or `to_dict()` output."""
        d = json.loads(data) if isinstance(data, str) else dict(data)
        tag = d.pop("type", None)
        if tag not in REGISTRY:
            raise ValueError(f"unknown criterion type {tag!r}; known: {', '.join(sorted(REGISTRY))}")
        return REGISTRY[tag]._from_dict(d)

    @classmethod
    def _from_dict(cls, d: dict) -> Criterion:
        return cls(**{k: _decode(v) for k, v in d.items()})


@dataclass(frozen=True, eq=False)
class Sum(Criterion):
    """The sum of several criteria."""

    terms: tuple[Criterion, ...]

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return sum(t.loss(joints, features) for t in self.terms)


def _masked_mean_sq(diff: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Σ mask·diff² / (number of masked points) per sample. diff (B, F, J, 3), mask (…, F, J, 3)."""
    mask = mask.expand_as(diff)
    points = mask.amax(dim=-1).flatten(1).sum(dim=1).clamp_min(1.0)
    return (mask * diff.square()).flatten(1).sum(dim=1) / points


@dataclass(frozen=True, eq=False)
class JointTarget(Criterion):
    """Joint positions at given frames, joints and axes.

    target ([B,] F, 22, 3) metres; mask ([B,] F, 22, 3) of 0/1 (which frame, joint, axis counts).
    loss = weight · Σ mask (joints − target)² / number of (frame, joint) points with a masked axis.
    JSON stores only the masked entries.
    """

    target: np.ndarray
    mask: np.ndarray
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "target", _array(self.target))
        object.__setattr__(self, "mask", _array(self.mask))
        if self.target.shape[-2:] != (NUM_JOINTS, 3) or self.mask.shape[-2:] != (NUM_JOINTS, 3):
            raise ValueError(f"target and mask must be ([B,] F, {NUM_JOINTS}, 3), got {self.target.shape} "
                             f"and {self.mask.shape}")

    @staticmethod
    def at(frames: int, points: list[tuple[int, int, tuple[float, float, float]]], weight: float = 1.0) -> JointTarget:
        """Sparse targets: points = [(frame, joint, (x, y, z)), ...] on a motion of `frames` frames."""
        target = np.zeros((frames, NUM_JOINTS, 3), np.float32)
        mask = np.zeros_like(target)
        for f, j, p in points:
            if not (0 <= f < frames and 0 <= j < NUM_JOINTS):
                raise ValueError(f"target at frame {f}, joint {j} is outside {frames} frames x {NUM_JOINTS} joints")
            target[f, j], mask[f, j] = p, 1.0
        return JointTarget(target, mask, weight)

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        return self.weight * _masked_mean_sq(joints - _t(self.target, joints), _t(self.mask, joints))

    def to_dict(self) -> dict:
        m = np.broadcast_to(self.mask, self.target.shape)
        idx = np.flatnonzero(m)
        return {"type": self.tag, "shape": list(self.target.shape), "index": idx.tolist(),
                "value": self.target.ravel()[idx].tolist(), "mask_value": m.ravel()[idx].tolist(),
                "weight": self.weight}

    @classmethod
    def _from_dict(cls, d: dict) -> JointTarget:
        """Inverse of `to_dict`; the mask comes back at the target's shape."""
        target = np.zeros(d["shape"], np.float32)
        mask = np.zeros(d["shape"], np.float32)
        target.ravel()[d["index"]] = d["value"]
        mask.ravel()[d["index"]] = d["mask_value"]
        return cls(target, mask, d["weight"])


@dataclass(frozen=True, eq=False)
class FeatureTarget(Criterion):
    """The decoded motion's normalised features (the prior's 263 per frame) against target ([B,] F, 263):
    weight · mean squared difference. Root velocities and heading are local per frame, so unlike joint
    positions (where a root off by metres needs every earlier frame's velocity changed) a fit to them is
    well conditioned for a motion that travels (the import's lead phase, `editing.problems.import_problem`)."""

    target: np.ndarray
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "target", _array(self.target))
        if self.target.ndim not in (2, 3) or self.target.shape[-1] != FEATURE_DIM:
            raise ValueError(f"target must be ([B,] F, {FEATURE_DIM}) features, got {self.target.shape}")

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return self.weight * (features - _t(self.target, features)).square().flatten(1).mean(dim=1)


@dataclass(frozen=True, eq=False)
class RootPath(Criterion):
    """The pelvis at given frames: frames (K,) ints, points ([B,] K, len(axes)) metres.

    axes "xz" (ground path) or "xyz"; sparse (a few frames) or dense (every frame).
    loss = weight · mean over the K frames of the squared distance on those axes.
    """

    frames: np.ndarray
    points: np.ndarray
    axes: str = "xz"
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "frames", _array(self.frames, np.int64))
        object.__setattr__(self, "points", _array(self.points))
        if self.axes not in AXES:
            raise ValueError(f"axes must be one of {', '.join(AXES)}, got {self.axes!r}")
        if self.points.shape[-2:] != (len(self.frames), len(AXES[self.axes])):
            raise ValueError(f"points must be ([B,] {len(self.frames)}, {len(AXES[self.axes])}) for "
                             f"{len(self.frames)} frames on axes {self.axes}, got {self.points.shape}")

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        root = joints[:, self.frames.tolist(), 0][..., list(AXES[self.axes])]  # (B, K, A)
        return self.weight * (root - _t(self.points, joints)).square().sum(-1).mean(-1)


@dataclass(frozen=True, eq=False)
class KeyframePose(Criterion):
    """Whole poses at given frames: frames (K,), poses ([B,] K, 22, 3) metres.

    relative: compare poses with the pelvis's xz removed (the pose, not where it stands).
    loss = weight · mean over frames and joints of the squared distance.
    """

    frames: np.ndarray
    poses: np.ndarray
    relative: bool = False
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "frames", _array(self.frames, np.int64))
        object.__setattr__(self, "poses", _array(self.poses))
        if self.poses.shape[-3:] != (len(self.frames), NUM_JOINTS, 3):
            raise ValueError(f"poses must be ([B,] {len(self.frames)}, {NUM_JOINTS}, 3), got {self.poses.shape}")

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        pred, ref = joints[:, self.frames.tolist()], _t(self.poses, joints)
        if self.relative:
            pred, ref = ground_relative(pred), ground_relative(ref)
        return self.weight * (pred - ref).square().sum(-1).flatten(1).mean(-1)


@dataclass(frozen=True, eq=False)
class Obstacles(Criterion):
    """Circles on the ground to keep out of: centers (K, 2) xz metres, radii (K,), for `joints`.

    loss = weight · mean over frames and joints of Σ_k relu(r_k + margin − distance_xz)².
    """

    centers: np.ndarray
    radii: np.ndarray
    joints: tuple[int, ...] = (0,)
    margin: float = 0.0
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "centers", _array(self.centers).reshape(-1, 2))
        object.__setattr__(self, "radii", _array(self.radii).reshape(-1))
        object.__setattr__(self, "joints", tuple(int(j) for j in self.joints))
        if len(self.centers) != len(self.radii):
            raise ValueError(f"{len(self.centers)} centers but {len(self.radii)} radii; give one radius per circle")

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        p = joints[:, :, list(self.joints)][..., [0, 2]]  # (B, F, J, 2)
        dist = (p[..., None, :] - _t(self.centers, joints)).norm(dim=-1)  # (B, F, J, K)
        inside = torch.relu(_t(self.radii, joints) + self.margin - dist)
        return self.weight * inside.square().sum(-1).flatten(1).mean(-1)


@dataclass(frozen=True, eq=False)
class FootSkating(Criterion):
    """Horizontal foot speed while in contact: feet below `height` (soft, width `softness`) should not slide.

    loss = weight · mean over transitions and foot joints of c · |Δxz|² (m²/frame²), with
    c = sigmoid((height − max(y_t, y_t+1)) / softness) the soft contact of the transition.
    """

    feet: tuple[int, ...] = (7, 8, 10, 11)
    height: float = 0.05
    softness: float = 0.01
    weight: float = 1.0

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        p = joints[:, :, list(self.feet)]  # (B, F, 4, 3)
        step = (p[:, 1:] - p[:, :-1])[..., [0, 2]].square().sum(-1)
        top = torch.maximum(p[:, 1:, :, 1], p[:, :-1, :, 1])
        contact = torch.sigmoid((self.height - top) / self.softness)
        return self.weight * (contact * step).flatten(1).mean(-1)


@dataclass(frozen=True, eq=False)
class Grounded(Criterion):
    """Some foot on the floor: loss = weight · mean over frames of relu(min over `feet` of y − height)².

    Pairs with FootSkating, which alone can be met by lifting the feet off the floor.
    """

    feet: tuple[int, ...] = (7, 8, 10, 11)
    height: float = 0.02
    weight: float = 1.0

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        lowest = joints[:, :, list(self.feet), 1].amin(dim=-1)  # (B, F)
        return self.weight * torch.relu(lowest - self.height).square().mean(-1)


@dataclass(frozen=True, eq=False)
class Jerk(Criterion):
    """Smooth motion: loss = weight · mean over frames and joints of the squared third difference of the
    joint positions, in (m/s³)² at `fps` (the quantity whose magnitude the jitter metric averages)."""

    fps: float = float(FPS)
    weight: float = 1.0

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        d3 = joints[:, 3:] - 3 * joints[:, 2:-1] + 3 * joints[:, 1:-2] - joints[:, :-3]
        return self.weight * (d3 * self.fps**3).square().sum(-1).flatten(1).mean(-1)


@dataclass(frozen=True, eq=False)
class GroundPenetration(Criterion):
    """Joints below the floor y = `floor`: loss = weight · mean over frames, joints of relu(floor − y)²."""

    floor: float = 0.0
    weight: float = 1.0

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        return self.weight * torch.relu(self.floor - joints[..., 1]).square().flatten(1).mean(-1)


@dataclass(frozen=True, eq=False)
class ContentPreservation(Criterion):
    """Stay close to a reference motion where nothing is asked: reference ([B,] F, 22, 3) metres,
    weights ([B,] F, 22) in [0, 1] (0 on the edited joints and frames).

    pose term: ground-relative joints (pelvis xz removed) at the weighted (frame, joint)s;
    root term: the pelvis xz path, weighted by the pelvis column of `weights`.
    loss = pose_weight · Σ w |Δpose|² / Σ w  +  root_weight · Σ w₀ |Δroot_xz|² / Σ w₀ (m²).
    """

    reference: np.ndarray
    weights: np.ndarray
    pose_weight: float = 1.0
    root_weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "reference", _array(self.reference))
        object.__setattr__(self, "weights", _array(self.weights))
        if self.reference.shape[-2:] != (NUM_JOINTS, 3) or self.weights.shape[-1] != NUM_JOINTS:
            raise ValueError(f"reference must be ([B,] F, {NUM_JOINTS}, 3) and weights ([B,] F, {NUM_JOINTS}), got "
                             f"{self.reference.shape} and {self.weights.shape}")

    @staticmethod
    def around(reference: np.ndarray, frames: list[int], ramp: int = 10, free_joints: tuple[int, ...] = (),
               hold_root: bool = False, **kw) -> ContentPreservation:
        """Preserve everything except near the edited `frames`: the weight rises linearly from 0 at an
        edited frame to 1 at `ramp` frames away; `free_joints` get weight 0 everywhere.
        hold_root: keep the pelvis path at full weight at every frame (joint edits that should not walk)."""
        ref = np.asarray(reference, np.float32)
        n = ref.shape[-3]
        dist = np.full(n, np.inf)
        for f in frames:
            dist = np.minimum(dist, np.abs(np.arange(n) - f))
        w = np.clip(dist / max(ramp, 1), 0.0, 1.0)[:, None].repeat(NUM_JOINTS, 1)
        w[:, list(free_joints)] = 0.0
        if hold_root:
            w[:, 0] = 1.0
        return ContentPreservation(ref, w.astype(np.float32), **kw)

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        _check_joints(joints)
        ref, w = _t(self.reference, joints), _t(self.weights, joints).expand(joints.shape[:-1])
        pose = (ground_relative(joints) - ground_relative(ref)).square().sum(-1)  # (B, F, 22)
        pose = (w * pose).flatten(1).sum(-1) / w.flatten(1).sum(-1).clamp_min(1e-6)
        w0 = w[..., 0]
        root = (joints[..., 0, :] - ref[..., 0, :])[..., [0, 2]].square().sum(-1)  # (B, F)
        root = (w0 * root).sum(-1) / w0.sum(-1).clamp_min(1e-6)
        return self.pose_weight * pose + self.root_weight * root
