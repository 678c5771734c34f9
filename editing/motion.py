"""The session's plain values: `EditConfig` / `Settings` (how edits run), `Detail`, errors; `Motion`
(what is shown) is dno.motion.motion's, re-exported here.

Everything here is immutable and holds numpy arrays only, so the GUI thread can read it without
touching torch.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from dno.motion.motion import Motion, readonly
from dno.motion.skeleton import JOINT_NAMES, NUM_JOINTS
from dno.optim.run import Decoding

__all__ = ["Detail", "EditConfig", "EditError", "Motion", "Settings", "joint_index", "readonly"]


class EditError(ValueError):
    """An edit, import or file operation that was refused; the session is unchanged."""


def joint_index(joint: str | int) -> int:
    """The index of a t2m joint given by name ("right_wrist") or index; a clear error otherwise."""
    if isinstance(joint, (int, np.integer)) and not isinstance(joint, bool):
        if 0 <= int(joint) < NUM_JOINTS:
            return int(joint)
        raise EditError(f"joint index {joint} is outside 0..{NUM_JOINTS - 1}")
    if isinstance(joint, str) and joint in JOINT_NAMES:
        return JOINT_NAMES.index(joint)
    raise EditError(f"unknown joint {joint!r}; use one of: {', '.join(JOINT_NAMES)}")


@dataclass(frozen=True)
class EditConfig:
    """How an interactive edit's DNO run is set up (see editing.problems).

    The paper's settings (300 steps, 50 warm-up steps, cosine decay, 10 DDIM steps) take minutes on
    a CPU; these are tuned for a converged drag inside a second (measured by `python -m bench.edit`).
    """

    solver: str = "gauss-newton"  # point edits start with latent Gauss-Newton steps (dno.optim.rows); "dno": never
    gn_iterations: int = 24  # at most this many Gauss-Newton steps per target before DNO steps take over
    gn_damping: float = 1e-3
    gn_reach_cm: float = 10.0  # ... each asking a point to move at most this far (0: the whole way at once)
    gn_threads: int = 2  # threads computing a Jacobian's rows (each a backward pass; 2: both cores of a laptop)
    gn_anchors: bool = True  # Gauss-Newton rows also hold the pelvis ground position outside the edit
    anchor_tol_cm: float = 3.0  # ... to within this when a Gauss-Newton run stops
    lr: float = 0.05  # DNO steps: constant after a short warm-up, no decay
    warmup: int = 5  # DNO steps of linear lr warm-up: Adam's first step is a sign step (docs/EDIT_SETTINGS.md)
    optimizer: str = "adam"  # "adam" (the paper's) or "sgd" (heavy ball along the normalised gradient)
    momentum: float = 0.9  # sgd only
    max_steps: int = 40  # per target: a coalesced target update gives the run this many steps again
    tol_cm: float = 2.0  # stop once the edited constraint is within this (RMS over its points)
    lambda_decorr: float = 1e3
    lambda_cont: float = 0.0  # ‖z − z_start‖ penalty; the explicit content term below does the work
    content_weight: float = 1.0  # ContentPreservation of pose and root path away from the edit
    ramp: int = 10  # frames over which content preservation fades in around the edit
    hold_root: bool = True  # joint drags, pins and keyframes keep the whole pelvis path (no walking off)
    kinematic: bool = True  # drags show and commit the limb put at the target by IK, the rest of the body kept
    settle_s: float = 0.3  # kinematic drags: the prior's run ends this long after the newest target (0: at tol)
    window: int = 15  # > 0: only latent frames within this many frames of the edit change (0: the whole latent)
    task_steps: int = 300  # whole-motion tasks (generate-by-task, in-between, blend, complete, refine)
    task_lr: float = 0.05
    task_gn_iterations: int = 12  # in-between: Gauss-Newton steps on the key poses (docs/EDIT_SETTINGS.md)
    task_tol_cm: float = 3.0  # tasks with a stop (in-between keys, blend targets) end once within this
    task_warp_steps: int = 10  # in-between, blend: this many DNO steps, then a motion warp meets the keys (0: long run)
    task_warm_lr: float = 0.02  # ... their lr from a warm start (the current latent), task_lr from noise
    task_warp_s: float = 4.0  # ... and those steps stop once they have run this long (a loaded machine; 0: no limit)
    warp_ramp: int = 30  # frames over which an in-between's warp eases out from each key (docs/EDIT_SETTINGS.md)
    fit_steps: int = 150  # import: DNO fit after inversion
    fit_lead_steps: int = 50  # ... the first of them on the take's features (problems.import_problem)
    fit_tol_cm: float = 1.0
    keep_detail: bool = True  # imports keep what the fit misses as offsets on every decoded motion (Detail)

    def __post_init__(self):
        if self.lr <= 0 or self.max_steps < 1 or self.gn_threads < 1 or self.tol_cm < 0 or self.task_steps < 1 \
                or self.fit_steps < 0 or self.fit_lead_steps < 0 or self.task_warp_steps < 0 or self.warp_ramp < 1 \
                or self.optimizer not in ("adam", "sgd") \
                or self.solver not in ("gauss-newton", "dno"):
            raise EditError(f"invalid EditConfig {self}: lr > 0, max_steps >= 1, gn_threads >= 1, tol_cm >= 0, "
                            f"task_steps >= 1, fit_steps >= 0, fit_lead_steps >= 0, task_warp_steps >= 0, "
                            f"warp_ramp >= 1, optimizer 'adam' or 'sgd', solver 'gauss-newton' or 'dno' are required")


@dataclass(frozen=True, eq=False)
class Detail:
    """What the prior's fit of an imported motion misses: per-frame joint offsets (F, 22, 3) float32
    metres, added to every decoded motion of the document, so an import shows (and edits keep) the
    captured motion exactly instead of its 5-7 cm approximation by the latent. Compares by content."""

    offsets: np.ndarray
    digest: str = ""

    def __post_init__(self):
        a = readonly(self.offsets)
        if a.ndim != 3 or a.shape[1:] != (NUM_JOINTS, 3) or not np.all(np.isfinite(a)):
            raise EditError(f"detail offsets must be finite (F, {NUM_JOINTS}, 3), got {a.shape}")
        object.__setattr__(self, "offsets", a)
        object.__setattr__(self, "digest", hashlib.sha256(a.tobytes()).hexdigest()[:16])

    @property
    def frames(self) -> int:
        return len(self.offsets)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Detail) and other.digest == self.digest

    def __hash__(self) -> int:
        return hash(self.digest)


@dataclass(frozen=True)
class Settings:
    """Decoding and edit settings of a document; part of every history entry.

    ddim_steps: the DDIM chain a latent is decoded with (a latent only means its motion under the
    chain it was made for). content / style: optional labels of the prior; guidance: their
    classifier-free guidance scale; 1.0 (the labelled model alone) by default, as guidance slows drags
    (docs/EDIT_SETTINGS.md).
    detail: offsets added to every decoded motion of an imported document (see `Detail`), or None.
    student: decode and optimise through the prior's distilled student of its sampler (dno.prior.distill;
    `Prior.student_timesteps`: the shipped one calls the student, then the teacher once at step 100)
    instead of the ddim_steps chain (the prior must carry one). Off by default: its motion is far more
    natural than the 2-step chain's, but a root path drawn on a captured clip jitters more and keeps less
    of its pose, and an in-between's planted toes slide farther (assets/MODEL_CARD.md). Like ddim_steps,
    it is part of what a latent means.
    """

    ddim_steps: int = 2
    content: str | None = None
    style: str | None = None
    guidance: float = 1.0
    edit: EditConfig = field(default_factory=EditConfig)
    detail: Detail | None = None
    student: bool = False

    def __post_init__(self):
        if not 1 <= self.ddim_steps <= 1000:
            raise EditError(f"ddim_steps must be in 1..1000, got {self.ddim_steps}")

    def to_dict(self) -> dict:
        """JSON-able; the detail is named by its digest (a project stores the array beside it)."""
        d = asdict(replace(self, detail=None))
        d["detail"] = self.detail.digest if self.detail is not None else None
        return d

    @staticmethod
    def from_dict(d: dict, details: dict[str, Detail] | None = None) -> Settings:
        known = {f.name for f in fields(EditConfig)}
        edit = EditConfig(**{k: v for k, v in dict(d.get("edit", {})).items() if k in known})
        top = {f.name for f in fields(Settings)} - {"edit", "detail"}
        digest = d.get("detail")
        if digest is not None and digest not in (details or {}):
            raise EditError(f"the settings refer to detail offsets {digest!r} that the file does not contain")
        return Settings(**{k: v for k, v in d.items() if k in top}, edit=edit,
                        detail=(details or {}).get(digest) if digest is not None else None)

    @property
    def decoding(self) -> Decoding:
        """How a latent of this document decodes, as dno.optim.run takes it."""
        offsets = self.detail.offsets if self.detail is not None else None
        return Decoding(self.ddim_steps, self.content, self.style, self.guidance, offsets, self.student)

    def without_detail(self) -> Settings:
        return replace(self, detail=None) if self.detail is not None else self

    def with_edit(self, **kw) -> Settings:
        return replace(self, edit=replace(self.edit, **kw))
