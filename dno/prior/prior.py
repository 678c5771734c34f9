"""The trained prior as one object: denoiser + normalisation + skeleton + labels, saved as one file.

`Prior.decode(z, steps)` is the deterministic DDIM map from a latent to normalised features, the
map DNO optimises through; `Prior.to_joints` turns normalised features into joints (differentiable).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from dno.motion.representation import FEATURE_DIM, SLICES, features_to_joints
from dno.prior.diffusion import ALPHA_BAR, NUM_TRAIN_STEPS, Denoise, ddim_sample, ddim_timesteps, q_sample
from dno.prior.model import Denoiser, ModelConfig

ASSET = Path(__file__).resolve().parents[2] / "assets" / "prior.pt"
# The shipped student of ASSET's sampler (an fp16 snapshot of `dno.prior.distill`, with its student_refine_t):
# `load_prior()` attaches it, so the editor's student setting is there to turn on.
STUDENT_ASSET = ASSET.parent / "student.pt"
# An encoder of motion into that student's latents (`dno.prior.encoder`): an import's fit starts there.
STUDENT_ENCODER_ASSET = ASSET.parent / "student_encoder.pt"


# HumanML3D's `feat_bias` groups: their std is divided by the bias, so in normalised space the root
# motion and the foot contacts are that many times larger than the pose features: they weigh bias²
# more in the feature loss and stay visible under bias² times more noise (a higher SNR).
BIAS_GROUPS = ("root_rot_vel", "root_lin_vel", "root_y", "contact")


def bias_scale(feat_bias: float) -> np.ndarray:
    """(263,) divisor of the std: feat_bias on BIAS_GROUPS, 1 elsewhere."""
    scale = np.ones(FEATURE_DIM, dtype=np.float32)
    for name in BIAS_GROUPS:
        scale[SLICES[name]] = feat_bias
    return scale


def feature_stats(features: list[np.ndarray], feat_bias: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (263,) over all frames; std is averaged within each feature group (as
    HumanML3D does) so that near-constant coordinates are not blown up by normalisation, and
    divided by `feat_bias` on BIAS_GROUPS (HumanML3D uses 5; 1: none)."""
    allf = np.concatenate(features).astype(np.float64)
    mean, std = allf.mean(0), allf.std(0)
    for name, s in SLICES.items():
        if name not in ("root_rot_vel", "root_y"):
            std[s] = std[s].mean()
    std = np.maximum(std, 1e-3) / bias_scale(feat_bias)
    return mean.astype(np.float32), std.astype(np.float32)


def label_tensors(batch: int, content: int | None, style: int | None) -> tuple[torch.Tensor, torch.Tensor]:
    """The label indices (batch,) long of content and style for every sample (None: 0, no label)."""
    return (torch.full((batch,), content or 0, dtype=torch.long), torch.full((batch,), style or 0, dtype=torch.long))


@dataclass
class Prior:
    model: Denoiser
    mean: torch.Tensor  # (263,)
    std: torch.Tensor  # (263,)
    offsets: np.ndarray  # (22, 3) canonical skeleton
    content_names: list[str]
    style_names: list[str]
    ddim_steps: int = 10
    info: dict | None = None
    # The DDIM spacing of `sample` (`dno.prior.diffusion.ddim_timesteps`' shift): > 1 spends more of the
    # steps at the low SNR where a sample drawn from noise picks its mode. `decode`, the map DNO
    # optimises through (and dno.optim.optimize, editing), stays evenly spaced: there z is optimised.
    timestep_shift: float = 1.0
    # DDIM steps of `sample` (0: ddim_steps). A sample from noise gains from more steps where it picks
    # its mode, while DNO, which back-propagates through every step, keeps ddim_steps.
    sample_steps: int = 0
    # `sample` ends with `dno.motion.footlock.lock_feet` on the contacts the model predicts: its walks glide
    # (the chain's feet slide under a travelling body), and two-bone leg IK holds each foot in
    # contact on one spot. `sample_features`, `decode` and everything DNO does see the chain alone.
    foot_lock: bool = False
    # A one-call student of the sampler (`dno.prior.distill`): `decode(z, student=True)` and
    # `sample(..., student=True)` call it once, at diffusion step student_t, instead of a DDIM chain.
    student: Denoiser | None = None
    student_t: int = NUM_TRAIN_STEPS - 1
    # > 0: the student's chain has a second call, the teacher's own at this diffusion step, on the
    # student's motion noised back along z (one DDIM step from student_t): it restores the detail a
    # one-call regression averages away, for the cost of a 2-step chain (assets/MODEL_CARD.md).
    student_refine_t: int = 0
    # A progressive distillation's student (`dno.prior.progressive`) is called at every step of its own
    # short chain: these steps (empty: the one call at student_t).
    student_steps: tuple[int, ...] = ()
    # An encoder of normalised features into the student chain's latents (`dno.prior.encoder.encode`), trained
    # for this student: the start of an import's fit through the student. None: the fit starts from noise.
    student_encoder: Denoiser | None = None

    def normalize(self, feats: torch.Tensor) -> torch.Tensor:
        return (feats - self.mean) / self.std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean

    def to_joints(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised features (..., F, 263) → joints (..., F, 22, 3), differentiable."""
        return features_to_joints(self.denormalize(x))

    def denoiser(self, content: int | None = None, style: int | None = None, guidance: float = 1.0):
        """A (x_t, t) → x0 function, conditioned on label indices with classifier-free guidance."""
        if content is None and style is None:
            return self.model

        def guided(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            cond = self.model(x, t, *label_tensors(x.shape[0], content, style))
            if guidance == 1.0:
                return cond
            uncond = self.model(x, t)
            return uncond + guidance * (cond - uncond)

        return guided

    def student_denoiser(self, content: int | None = None, style: int | None = None) -> Denoise:
        """The student's chain as an (x, t) → x0 function of label indices: the student at student_t,
        the teacher (unguided) at the other step of `student_timesteps`; no guidance: the teacher's
        chain, guided or not, is what the student learned."""
        if self.student is None:
            raise ValueError("this prior has no student; distil one with `python -m dno.prior.distill` "
                             "(--export writes a prior file that carries it)")
        labels = content is not None or style is not None

        def chain(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            step = int(t[0])
            net = self.student if step == self.student_t or step in self.student_steps else self.model
            return net(x, t, *label_tensors(x.shape[0], content, style)) if labels else net(x, t)

        return chain

    def student_timesteps(self) -> list[int]:
        """The student chain's diffusion steps: its own call (or its own chain's, `student_steps`), then the
        teacher's at student_refine_t if set."""
        if self.student_steps:
            return list(self.student_steps) + ([self.student_refine_t] if self.student_refine_t > 0 else [])
        return student_chain(self.student_t, self.student_refine_t)

    def decode(self, z: torch.Tensor, steps: int | None = None, student: bool = False, **cond) -> torch.Tensor:
        """Latent z (B, F, 263) → normalised x0 (B, F, 263) by deterministic DDIM (`steps` evenly spaced
        steps), or with `student` by the student's chain (`student_timesteps`; steps and guidance do not apply)."""
        if student:
            cond.pop("guidance", None)
            return ddim_sample(self.student_denoiser(**cond), z, self.student_timesteps())
        return ddim_sample(self.denoiser(**cond), z, ddim_timesteps(steps or self.ddim_steps))

    def sampling_timesteps(self, steps: int | None = None) -> list[int]:
        """The DDIM steps of drawing a sample from noise (default: the prior's own sample_steps, else
        ddim_steps), with its shift."""
        return ddim_timesteps(steps or self.sample_steps or self.ddim_steps, shift=self.timestep_shift)

    def label(self, content: str | None, style: str | None) -> dict:
        out = {}
        for key, value, names in (("content", content, self.content_names), ("style", style, self.style_names)):
            if value is not None:
                if value not in names:
                    raise ValueError(f"unknown {key} '{value}'; choose one of: {', '.join(names)}")
                out[key] = names.index(value) + 1
        return out

    def sample(self, n: int, frames: int, seed: int = 0, ddim_steps: int | None = None,
               content: str | None = None, style: str | None = None, guidance: float = 2.0,
               foot_lock: bool | None = None, student: bool = False) -> np.ndarray:
        """n motions of `frames` frames → joints (n, frames, 22, 3) float32 (seeded); the feet locked
        when foot_lock (default: the prior's own setting); by the student's one call when student."""
        x = self.sample_features(n, frames, seed, ddim_steps, content, style, guidance, student)
        return self.joints_of(x, self.foot_lock if foot_lock is None else foot_lock)

    def joints_of(self, x: torch.Tensor, foot_lock: bool) -> np.ndarray:
        """Normalised features (n, F, 263) → joints (n, F, 22, 3) float32, the feet locked on the
        features' own contacts when foot_lock."""
        from dno.motion.footlock import lock_feet

        with torch.no_grad():
            joints = self.to_joints(x).numpy()
            if not foot_lock:
                return joints
            return lock_feet(joints, self.denormalize(x)[..., SLICES["contact"]].numpy()).astype(np.float32)

    def sample_features(self, n: int, frames: int, seed: int = 0, ddim_steps: int | None = None,
                        content: str | None = None, style: str | None = None, guidance: float = 2.0,
                        student: bool = False) -> torch.Tensor:
        """Normalised features (n, frames, 263) of n seeded samples (the same latents with or without
        the student: it maps each to what the sampler makes of it)."""
        g = torch.Generator().manual_seed(seed)
        z = torch.randn(n, frames, FEATURE_DIM, generator=g)
        cond = self.label(content, style)
        with torch.no_grad():
            if student:
                return self.decode(z, student=True, **cond)
            denoise = self.denoiser(guidance=guidance, **cond) if cond else self.model
            return ddim_sample(denoise, z, self.sampling_timesteps(ddim_steps))

    def save(self, path: Path, half: bool = True) -> None:
        """The prior file (fp16 weights when half); a student, if any, rides along (`student_state`)."""
        state = weights_of(self.model, half)
        student = (student_state(self.student, self.student_t, half, self.student_refine_t, self.student_steps)
                   if self.student is not None else {})
        torch.save({**student, "model_config": self.model.cfg.to_dict(), "model": state, "mean": self.mean,
                    "std": self.std, "offsets": self.offsets, "content_names": self.content_names,
                    "style_names": self.style_names,
                    "ddim_steps": self.ddim_steps, "timestep_shift": self.timestep_shift,
                    "sample_steps": self.sample_steps, "foot_lock": self.foot_lock,
                    "info": self.info or {}}, path)


def save_atomic(obj: dict, path: Path) -> None:
    """torch.save obj to path through a temporary file renamed over it: a crash mid-save keeps the previous file."""
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def student_chain(student_t: int, refine_t: int = 0) -> list[int]:
    """A student chain's DDIM steps: the student's call at student_t, then (refine_t > 0) the teacher's at refine_t."""
    return [student_t, refine_t] if refine_t > 0 else [student_t]


def weights_of(model: torch.nn.Module, half: bool = True) -> dict[str, torch.Tensor]:
    """The model's state dict, floating-point tensors in fp16 when half."""
    return {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}


def student_state(student: Denoiser, student_t: int, half: bool = True, refine_t: int = 0,
                  steps: tuple[int, ...] = ()) -> dict:
    """The entries a prior file (or a distillation snapshot) holds for a student, its chain's second call and
    (a progressive distillation's) the steps of its own chain."""
    return {"student_config": student.cfg.to_dict(), "student": weights_of(student, half), "student_t": student_t,
            "student_refine_t": refine_t, "student_steps": list(steps)}


def denoiser_of(config: dict, weights: dict[str, torch.Tensor]) -> Denoiser:
    """A frozen Denoiser in float32, eval mode, from a saved config and state dict (fp16 or not)."""
    model = Denoiser(ModelConfig.from_dict(config))
    model.load_state_dict({k: v.float() for k, v in weights.items()})
    return model.eval().requires_grad_(False)


def fingerprint(model: torch.nn.Module) -> str:
    """A short hash of the model's fp16 weights: which student an encoder was trained for."""
    h = hashlib.sha256()
    for name, value in sorted(weights_of(model).items()):
        h.update(name.encode())
        h.update(value.numpy().tobytes())
    return h.hexdigest()[:16]


ENCODER_T = 500  # the diffusion step an encoder's denoiser sees the motion noised to (dno.prior.encoder)


def encode(encoder: torch.nn.Module, x: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """A student encoder's latent z (B, F, 263) of normalised features x (B, F, 263) and a seed's noise (B, F, 263):
    x noised to step ENCODER_T with that noise, and the noise the encoder's denoiser says is in it
    (`dno.prior.encoder`: at its init, the teacher's estimate, ≈ the noise itself)."""
    t = torch.full((x.shape[0],), ENCODER_T, dtype=torch.long)
    ab = ALPHA_BAR[ENCODER_T].to(x.dtype)
    xt = q_sample(x, t, noise)
    return (xt - ab.sqrt() * encoder(xt, t)) / (1 - ab).sqrt()


def encoder_of(state: dict, student: Denoiser | None, source: str) -> Denoiser:
    """The encoder (frozen, float32) of a `dno.prior.encoder.ship_encoder` file's entries `state` (or of a run's
    last.pt: its EMA); a ValueError when it was trained for another student than `student`."""
    if "encoder" not in state:
        raise ValueError(f"{source} holds no encoder; ship one with `python -m dno.prior.encoder --ship`")
    if student is None or fingerprint(student) != state["student_fingerprint"]:
        raise ValueError(f"{source} encodes for another student ({state['student_fingerprint']}) than this "
                         f"prior's; train one for it with `python -m dno.prior.encoder`")
    if state.get("encoder_t") != ENCODER_T:
        raise ValueError(f"{source} encodes at step {state.get('encoder_t')}, this code at {ENCODER_T}; train one "
                         f"with `python -m dno.prior.encoder`")
    return denoiser_of(state["model_config"], state["ema"] if "ema" in state else state["encoder"])


def student_of(state: dict) -> tuple[Denoiser, int, int, tuple[int, ...]]:
    """The student (frozen, float32), its step, its chain's second call (0: none; files from before it
    have none) and its own chain's steps (empty: one call) from `student_state`'s entries."""
    return (denoiser_of(state["student_config"], state["student"]), int(state["student_t"]),
            int(state.get("student_refine_t", 0)), tuple(int(t) for t in state.get("student_steps", ())))


def rescaled(prior: Prior, factor: np.ndarray) -> Prior:
    """The same denoiser on features normalised with std / factor (263,): its input convolution
    takes x / factor and its output convolution gives x0 * factor, so a clean input maps to the
    same motion. Noise then weighs differently per feature: a fine-tune adapts to that."""
    import copy

    k = torch.as_tensor(factor, dtype=torch.float32)
    model = copy.deepcopy(prior.model)
    with torch.no_grad():
        model.in_conv.weight.div_(k[None, :, None])
        model.out_conv.weight.mul_(k[:, None, None])
        model.out_conv.bias.mul_(k)
    return replace(prior, model=model, mean=prior.mean.clone(), std=prior.std / k)


def load_prior(path: Path | str | None = None) -> Prior:
    """Load a prior file (default: the shipped assets/prior.pt, which gets the shipped student attached)
    in float32, eval mode.

    A training checkpoint (runs/*/last.pt) also loads: its EMA weights are used.
    """
    path = Path(path or ASSET)
    shipped = path.resolve() == ASSET
    if not path.exists():
        raise FileNotFoundError(f"no prior at {path}; train one with `python -m dno.prior.train` or pass --ckpt")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = denoiser_of(ck["model_config"], ck["ema"] if "ema" in ck else ck["model"])
    prior = Prior(model, ck["mean"].float(), ck["std"].float(), np.asarray(ck["offsets"]),
                  list(ck["content_names"]), list(ck["style_names"]), int(ck.get("ddim_steps", 10)), ck.get("info"),
                  float(ck.get("timestep_shift", 1.0)), int(ck.get("sample_steps", 0)),
                  bool(ck.get("foot_lock", False)))
    if "student" not in ck and shipped and STUDENT_ASSET.exists():
        ck = torch.load(STUDENT_ASSET, map_location="cpu", weights_only=False)
    if "student" in ck:
        prior.student, prior.student_t, prior.student_refine_t, prior.student_steps = student_of(ck)
    if shipped and prior.student is not None and STUDENT_ENCODER_ASSET.exists():
        state = torch.load(STUDENT_ENCODER_ASSET, map_location="cpu", weights_only=False)
        try:
            prior.student_encoder = encoder_of(state, prior.student, str(STUDENT_ENCODER_ASSET))
        except ValueError as e:  # the student was shipped again without its encoder: imports start from noise
            warnings.warn(str(e), stacklevel=2)
    return prior
