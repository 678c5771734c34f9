"""The paper's tasks as builders of (criterion, initial latent, DNO settings), plus motion → latent.

Every builder returns a `Task`; `solve(prior, task)` runs it. Joints are (B, F, 22, 3) metres in
the prior's canonical placement (frame 0's pelvis at the xz origin facing +Z, as
`dno.motion.representation.features_to_joints` decodes every latent), e.g. `dno.prior.data.windows_from_files`.
Defaults follow the paper (Karunratanakul et al. 2024, sec. 4-5 and appendix B): lr 0.05, 50
warm-up steps, cosine decay, λ_decorr 1e3; ~300 steps for edits, 500 for refinement-like tasks,
1000 for blending.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from dno.motion.placement import GROUND, heading, rotate_y
from dno.motion.representation import FEATURE_DIM, joints_to_features
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES, NUM_JOINTS
from dno.optim.criteria import (
    ContentPreservation,
    Criterion,
    FeatureTarget,
    FootSkating,
    Grounded,
    Jerk,
    JointTarget,
    KeyframePose,
    Obstacles,
    RootPath,
)
from dno.optim.offsets import DEFAULT as DEFAULT_OFFSETS
from dno.optim.offsets import OffsetFit, fit_offsets
from dno.optim.optimize import DNO, DNOConfig, DNOResult, StepInfo
from dno.optim.rows import point_rows
from dno.prior.diffusion import ddim_invert, ddim_timesteps
from dno.prior.prior import encode

_SPARSE = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist")
JOINT_SETS: dict[int, tuple[int, ...]] = {  # completion's observed joints, as indices in ascending order
    n: tuple(sorted(JOINT_NAMES.index(name) for name in names)) for n, names in (
        (6, _SPARSE), (8, (*_SPARSE, "left_shoulder", "right_shoulder")),
        (10, (*_SPARSE, "left_shoulder", "right_shoulder", "left_knee", "right_knee")))
}


# Our criteria are means over points in m², so the paper's λ_decorr 1e3 outweighed sparse targets
# ~30x; these settings and their measurements: assets/MODEL_CARD.md, "How the task settings were chosen".
SPARSE_DECORR = 100.0  # λ_decorr of in-betweening
INBETWEEN_JERK = 1e-7  # weight of a Jerk term in in-betweening (not in the paper): the frames between jitter without
BLEND_DECORR = SPARSE_DECORR
BLEND_JERK = INBETWEEN_JERK
BLEND_STEPS = 2000  # the fit still improves at the paper's 1000
INBETWEEN_STEPS = 1000
# In-betweening through the student (`student=True`): at the chain's settings its key poses end 1.8x as far as the
# 4-step chain's (3.56 against 1.93 cm); larger steps with no decorrelation term bring them to 1.08x (2.09 cm; 1.16x
# on 8 other clips), at no more jitter (thirteenth sitting); twice the steps, each 3.7x cheaper than the chain's, to
# 0.91x on bench.dno's clips, 1.02x and 1.47x on two sets of 8 others: 1.18x over 20 (fourteenth sitting;
# assets/MODEL_CARD.md).
STUDENT_INBETWEEN = {"lr": 0.4, "lambda_decorr": 0.0, "steps": 2 * INBETWEEN_STEPS}
# Refinement (`refinement`; not the paper's bare criterion, which skates): foot terms and a Jerk term on the
# DNO criterion, through the prior's student when it has one, then smooth offsets back onto the input.
REFINE_STEPS = 300
REFINE_FEET = 100.0  # weight of FootSkating and of Grounded
REFINE_JERK = 3e-7
REFINE_LEAD_STEPS = 50  # the first steps fit the features of the input smoothed over REFINE_LEAD_SIGMA frames
REFINE_LEAD_SIGMA = 2.0  # (its root path and heading): a take that travels starts metres off, as an import's does
LEAD_WARMUP = 10  # warm-up steps of a lead and of the run after it


@dataclass(frozen=True)
class Task:
    """One DNO problem. observed: (B, F, 22) bool of the joints the task constrains (for evaluation)."""

    name: str
    criterion: Criterion
    z_init: torch.Tensor  # (B, F, 263)
    cfg: DNOConfig
    z_start: torch.Tensor | None = None
    stop: Criterion | None = None
    observed: np.ndarray | None = None
    offsets: OffsetFit | None = None  # after DNO, smooth offsets onto `goal` (B, F, 22, 3) (`fit_offsets`)
    goal: np.ndarray | None = None
    lead: np.ndarray | None = None  # joints (B, F, 22, 3): the first lead_steps steps fit their features instead
    lead_steps: int = 0


def solve(prior, task: Task, callback: Callable[[StepInfo], bool | None] | None = None) -> DNOResult:
    """Run a task's DNO to the end of its schedule (or its tolerance). With task.lead, its first lead_steps
    steps fit the lead's features (`FeatureTarget`) and the rest of the schedule starts from the latent that
    fitted them best; with task.offsets, the result's joints are the decoded motion plus the offsets
    (`DNOResult.offsets`)."""
    z0, cfg = task.z_init, task.cfg
    if task.lead is not None and 0 < task.lead_steps < cfg.steps:
        lead = feature_lead(prior, task.lead)
        lead_cfg = replace(cfg, steps=task.lead_steps, warmup=min(LEAD_WARMUP, task.lead_steps))
        led = DNO(prior, lead, z0, lead_cfg).run(callback)
        if led.reason == "cancelled":
            return led
        z0, cfg = led.z, replace(cfg, steps=cfg.steps - task.lead_steps, warmup=min(LEAD_WARMUP, cfg.warmup))
    res = DNO(prior, task.criterion, z0, cfg, z_start=task.z_start, stop=task.stop).run(callback)
    if task.offsets is None or task.goal is None:
        return res
    offsets = fit_offsets(res.joints, task.goal, task.offsets)
    return replace(res, joints=res.joints + offsets, offsets=offsets)


def polish(prior, task: Task, result: DNOResult, iterations: int = 8, denoiser=None) -> DNOResult:
    """Gauss-Newton steps (dno.optim.gauss_newton.solve_points) on the task's point constraints after DNO:
    DNO finds the motion, these steps pin its key poses or targets down (not in the paper). Samples
    whose criterion has no point rows, or is a root path (measured without), are left as they are."""
    from dno.optim.gauss_newton import solve_points

    crit = task.stop or task.criterion
    dno = DNO(prior, crit, result.z[:1], task.cfg, denoiser=denoiser)
    zs = []
    for b in range(len(result.z)):
        rows = None if isinstance(crit, RootPath) else point_rows(crit, b)
        z = result.z[b : b + 1]
        if rows is not None and iterations > 0:
            z = solve_points(lambda zz: prior.to_joints(dno.decode(zz)), z, rows, iterations).z
        zs.append(z)
    z = torch.cat(zs)
    with torch.no_grad():
        x = dno.decode(z)
        joints = prior.to_joints(x)
        loss = crit.loss(joints, x).numpy()
    return replace(result, z=z, x=x, joints=joints.numpy(), loss=loss)


def random_latent(batch: int, frames: int, seed: int = 0) -> torch.Tensor:
    """Seeded standard normal z (batch, frames, 263)."""
    return torch.randn(batch, frames, FEATURE_DIM, generator=torch.Generator().manual_seed(seed))


# A warm start keeps a latent that already decodes near a task's key poses (e.g. the current motion's) and
# mixes a seed's noise into the frames away from the keys, so seeds still give different alternatives.
WARM_MIX = 0.3  # share of the seed's noise in the middle of a warm start (0: the latent as it is)
WARM_RAMP = 30  # frames from the first / last frame over which that share ramps in from 0


def warm_latent(z: torch.Tensor | np.ndarray, seed: int, mix: float = WARM_MIX,
                ramp: int = WARM_RAMP) -> torch.Tensor:
    """z (B, F, 263) (a tensor or an array) mixed with the seed's noise ε as sqrt(1 − m²) z + m ε per
    frame (variance-preserving, so the latent stays a plausible input of the chain), m ramping from 0 at
    the first and last frame to `mix` `ramp` frames in."""
    z = z.float() if isinstance(z, torch.Tensor) else torch.from_numpy(np.array(z, np.float32))
    frames = z.shape[1]
    to_end = np.minimum(np.arange(frames), frames - 1 - np.arange(frames))
    m = torch.as_tensor(mix * np.clip(to_end / max(ramp, 1), 0.0, 1.0), dtype=z.dtype)[None, :, None]
    return torch.sqrt(1 - m * m) * z + m * random_latent(len(z), frames, seed).to(z.dtype)


def _joints(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, np.float32)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must be (B, F, {NUM_JOINTS}, 3) or (F, {NUM_JOINTS}, 3) metres, got {a.shape}")
    return a


def dense_target(joints: np.ndarray, observed: np.ndarray) -> JointTarget:
    """A JointTarget on the observed (B, F, 22) joints of joints (B, F, 22, 3) (all axes)."""
    mask = np.repeat(observed[..., None], 3, axis=-1).astype(np.float32)
    return JointTarget(joints * mask, mask)


# --- editing from a current latent ----------------------------------------------------------

def edit(prior, z: torch.Tensor, target: Criterion, edited_frames: list[int], free_joints: tuple[int, ...] = (),
         lambda_cont: float = 1e-3, content_weight: float = 1.0, ramp: int = 10, hold_root: bool = False,
         steps: int = 300, ddim_steps: int = 10, **cfg) -> Task:
    """Trajectory or joint/pose editing of the motion decoded from z (B, F, 263).

    The criterion is `target` (a JointTarget, RootPath, ...) plus content preservation of the
    current motion away from `edited_frames` (root path and ground-relative pose, weights ramping
    over `ramp` frames; hold_root keeps the whole pelvis path) and λ_cont ‖z − z_start‖ (the paper's
    latent penalty; alone it lets a joint drag slide the root, hence the explicit content term).
    The stop criterion is `target`. With student=True (a DNOConfig keyword) the current motion is the
    student's decode of z, the chain the edit then optimises through.
    """
    with torch.no_grad():
        reference = prior.to_joints(prior.decode(z, ddim_steps, student=cfg.get("student", False))).numpy()
    keep = ContentPreservation.around(reference, edited_frames, ramp, free_joints, hold_root,
                                      pose_weight=content_weight, root_weight=content_weight)
    criterion = target + keep if content_weight > 0 else target
    config = DNOConfig(steps=steps, lambda_cont=lambda_cont, ddim_steps=ddim_steps, **cfg)
    return Task("edit", criterion, z.detach().clone(), config, z_start=z.detach().clone(), stop=target)


def obstacle(goal: np.ndarray, centers: np.ndarray, radii: np.ndarray, frames: int = 120, batch: int = 1,
             seed: int = 0, steps: int = 300, ddim_steps: int = 10, margin: float = 0.1, **cfg) -> Task:
    """Reach `goal` (2,) xz with the pelvis at the last frame while keeping the pelvis out of the
    circles (centers (K, 2), radii (K,)); random initial latents."""
    goal = np.asarray(goal, np.float32).reshape(1, 2)
    criterion = RootPath(np.array([frames - 1]), goal) + Obstacles(centers, radii, margin=margin, weight=10.0)
    config = DNOConfig(steps=steps, ddim_steps=ddim_steps, seed=seed, **cfg)
    return Task("obstacle", criterion, random_latent(batch, frames, seed), config, stop=criterion)


# --- tasks on observed joints ---------------------------------------------------------------

def paper_refinement(noisy: np.ndarray, seed: int = 0, steps: int = 500, ddim_steps: int = 10,
                     z_init: torch.Tensor | None = None, jerk: float = 0.0, **cfg) -> Task:
    """The paper's refinement of observed joints (B, F, 22, 3): dense targets on every joint and frame,
    random init; jerk > 0 adds a Jerk term of that weight (not in the paper)."""
    noisy = _joints(noisy, "noisy")
    observed = np.ones(noisy.shape[:3], bool)
    z0 = random_latent(len(noisy), noisy.shape[1], seed) if z_init is None else z_init
    crit = dense_target(noisy, observed)
    return Task("refinement", crit + Jerk(weight=jerk) if jerk > 0 else crit, z0,
                DNOConfig(steps=steps, ddim_steps=ddim_steps, seed=seed, **cfg), observed=observed)


def refinement(noisy: np.ndarray, seed: int = 0, steps: int = REFINE_STEPS, ddim_steps: int = 10,
               z_init: torch.Tensor | None = None, jerk: float = REFINE_JERK, feet: float = REFINE_FEET,
               offsets: OffsetFit | None = DEFAULT_OFFSETS, student: bool | None = None,
               lead_steps: int = REFINE_LEAD_STEPS, **cfg) -> Task:
    """Refine noisy joints (B, F, 22, 3): the paper's dense targets plus FootSkating and Grounded (weight
    `feet`) and a Jerk term, through the prior's student when it has one (student None; False: the
    `ddim_steps` chain); the first `lead_steps` steps fit the features of the smoothed input (`solve`), and
    `offsets` (None: none) bring the input's slow motion back onto the result. The stop is the dense targets."""
    task = paper_refinement(noisy, seed, steps, ddim_steps, z_init, student=student, **cfg)  # the dense targets
    noisy, targets = _joints(noisy, "noisy"), task.criterion
    crit = targets + Jerk(weight=jerk) if jerk > 0 else targets
    crit = crit + (FootSkating(weight=feet) + Grounded(weight=feet)) if feet > 0 else crit
    lead = gaussian_filter1d(noisy, REFINE_LEAD_SIGMA, axis=1, mode="nearest") if lead_steps > 0 else None
    return replace(task, criterion=crit, stop=targets, offsets=offsets, goal=noisy if offsets else None, lead=lead,
                   lead_steps=lead_steps)


def completion(joints: np.ndarray, joint_set: int = 6, seed: int = 0, steps: int = 500, ddim_steps: int = 10,
               **cfg) -> Task:
    """Complete a motion from the paper's joint sets (6, 8 or 10 joints) observed at every frame."""
    if joint_set not in JOINT_SETS:
        raise ValueError(f"joint set must be one of {sorted(JOINT_SETS)}, got {joint_set}")
    joints = _joints(joints, "joints")
    observed = np.zeros(joints.shape[:3], bool)
    observed[:, :, list(JOINT_SETS[joint_set])] = True
    return Task(f"completion{joint_set}", dense_target(joints, observed), random_latent(len(joints), joints.shape[1],
                seed), DNOConfig(steps=steps, ddim_steps=ddim_steps, seed=seed, **cfg), observed=observed)


def inbetween(start: np.ndarray, end: np.ndarray, frames: int, hold: int = 1, seed: int = 0,
              ddim_steps: int = 10, jerk: float = INBETWEEN_JERK, **cfg) -> Task:
    """In-betweening: global poses at the first and last `hold` frames (start, end: (B, hold, 22, 3)
    or (B, 22, 3)); the start must be in the canonical placement (pelvis xz at the origin, facing +Z).

    INBETWEEN_STEPS steps, λ_decorr SPARSE_DECORR (not the paper's 1e3, see there); through the student
    (student=True) steps, lr and λ_decorr default to STUDENT_INBETWEEN's. Any DNOConfig field in cfg wins."""
    start, end = (np.asarray(p, np.float32) for p in (start, end))
    start, end = (p[:, None] if p.ndim == 3 else p for p in (start, end))
    if start.shape[1] != hold or end.shape[1] != hold:
        raise ValueError(f"start and end must hold {hold} poses each, got {start.shape} and {end.shape}")
    frame_ids = np.r_[np.arange(hold), np.arange(frames - hold, frames)]
    keys = KeyframePose(frame_ids, np.concatenate([start, end], axis=1))
    crit = keys + Jerk(weight=jerk) if jerk > 0 else keys
    observed = np.zeros((len(start), frames, NUM_JOINTS), bool)
    observed[:, frame_ids] = True
    defaults = STUDENT_INBETWEEN if cfg.get("student") else {"lambda_decorr": SPARSE_DECORR, "steps": INBETWEEN_STEPS}
    for key, value in defaults.items():
        cfg.setdefault(key, value)
    return Task("inbetween", crit, random_latent(len(start), frames, seed),
                DNOConfig(ddim_steps=ddim_steps, seed=seed, **cfg), stop=keys, observed=observed)


def align_after(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Motion b (B, Fb, 22, 3) turned and moved so it starts where and how a (B, Fa, 22, 3) ends."""
    ground = np.array(GROUND)
    out = [rotate_y(bi - bi[0, 0] * ground, heading(ai)[-1] - heading(bi)[0]) + ai[-1, 0] * ground
           for ai, bi in zip(a, b, strict=True)]
    return np.stack(out).astype(np.float32)


def blend_transition(seam: int, window: int) -> tuple[int, int]:
    """The frames [start, stop) of `blend`'s `window`-frame transition around the seam (a's frame count),
    where the blend has no targets."""
    return max(0, seam - window // 2), seam + (window - window // 2)


def blend(a: np.ndarray, b: np.ndarray, window: int = 10, seed: int = 0, steps: int = BLEND_STEPS,
          ddim_steps: int = 10, jerk: float = BLEND_JERK, **cfg) -> tuple[Task, np.ndarray]:
    """Blend a then b (appendix B): dense targets on both except a `window`-frame transition around the
    seam; λ_cont 0, γ 0; λ_decorr BLEND_DECORR and a Jerk term BLEND_JERK (appendix B: 1e3, none), over
    BLEND_STEPS steps (appendix B: 1000). Returns the task and the concatenated target (B, Fa + Fb, 22, 3)."""
    a, b = _joints(a, "a"), _joints(b, "b")
    target = np.concatenate([a, align_after(a, b)], axis=1)
    seam = a.shape[1]
    observed = np.ones(target.shape[:3], bool)
    start, stop = blend_transition(seam, window)
    observed[:, start:stop] = False
    cfg.setdefault("lambda_decorr", BLEND_DECORR)
    config = DNOConfig(steps=steps, ddim_steps=ddim_steps, lambda_cont=0.0, perturb=0.0,
                       seed=seed, **cfg)
    targets = dense_target(target, observed)
    crit = targets + Jerk(weight=jerk) if jerk > 0 else targets
    return Task("blend", crit, random_latent(len(a), target.shape[1], seed), config, observed=observed,
                stop=targets if jerk > 0 else None), target


# --- motion → latent ------------------------------------------------------------------------

def features_of(prior, joints: np.ndarray) -> torch.Tensor:
    """The prior's normalised features (B, F, 263) of joints (B, F, 22, 3) (canonical placement)."""
    joints = _joints(joints, "joints")
    return prior.normalize(torch.as_tensor(np.stack([joints_to_features(j, prior.offsets) for j in joints])))


def feature_lead(prior, joints: np.ndarray) -> FeatureTarget:
    """A lead phase's criterion: the prior's features of joints (B, F, 22, 3) (their root path and heading
    per frame, well conditioned for a motion that travels)."""
    return FeatureTarget(features_of(prior, joints).numpy())


def invert(prior, joints: np.ndarray, ddim_steps: int = 10, student: bool = False) -> torch.Tensor:
    """DDIM inversion of joints (B, F, 22, 3) (canonical placement) → z (B, F, 263) through the
    ddim_steps chain; with student, through the prior's sampling chain (`Prior.sampling_timesteps`),
    the chain `dno.prior.distill` teaches the student: the student's one call has no inverse, but it
    approximates that chain. Measured (bench.import_fit, assets/MODEL_CARD.md): through the current
    student that start is worse than the 2-step chain's inversion (median 82 cm against 13 cm)."""
    x0 = features_of(prior, joints)
    timesteps = prior.sampling_timesteps() if student else ddim_timesteps(ddim_steps)
    with torch.no_grad():
        return ddim_invert(prior.model, x0, timesteps)


def encode_student(prior, joints: np.ndarray, seed: int = 0) -> torch.Tensor | None:
    """The latent z (B, F, 263) the prior's student encoder (`dno.prior.encoder`) gives joints (B, F, 22, 3)
    (canonical placement) with the seed's noise: a start the student's chain brings near them. None when the
    prior has none."""
    if prior.student_encoder is None:
        return None
    x = features_of(prior, joints)
    with torch.no_grad():
        return encode(prior.student_encoder, x, random_latent(len(x), x.shape[1], seed))


@dataclass(frozen=True)
class LatentFit:
    """A latent for an imported motion: z (B, F, 263), its decoded joints, and the errors (cm, MPJPE
    over all joints and frames) of plain inversion and after the dense DNO fit."""

    z: torch.Tensor
    joints: np.ndarray
    inversion_cm: np.ndarray  # (B,)
    fit_cm: np.ndarray  # (B,)
    steps: int


def _mpjpe_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1).mean(axis=(1, 2)) * CM_PER_M


def fit_latent(prior, joints: np.ndarray, ddim_steps: int = 10, steps: int = 200, lr: float = 0.05,
               warmup: int = 10, tol_cm: float = 0.0, callback=None, student: bool = False, **cfg) -> LatentFit:
    """Motion → latent: DDIM inversion, then DNO on dense targets of every joint from there.

    Fit with the same `ddim_steps` that later edits use: a latent only decodes to the motion under
    the chain it was fitted for. tol_cm > 0 stops once the RMS joint error is below it. student: fit
    through the prior's one-call student, from the inversion of the chain it learned (`invert`).
    """
    joints = _joints(joints, "joints")
    z0 = invert(prior, joints, ddim_steps, student)
    with torch.no_grad():
        inv = prior.to_joints(prior.decode(z0, ddim_steps, student=student)).numpy()
    task = paper_refinement(joints, steps=steps, ddim_steps=ddim_steps, z_init=z0, lr=lr, warmup=warmup,
                            tol=(tol_cm / CM_PER_M) ** 2, student=student, **cfg)
    task = replace(task, name="fit")
    res = solve(prior, task, callback)
    return LatentFit(res.z, res.joints, _mpjpe_cm(inv, joints), _mpjpe_cm(res.joints, joints), res.steps)
