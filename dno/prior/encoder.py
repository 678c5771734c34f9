"""An encoder for the student's chain: `python -m dno.prior.encoder --run-dir runs/encoder [--ship OUT]`.

The student's chain (`Prior.decode(z, student=True)`) is not the DDIM chain, so DDIM inversion gives it no
start: an import's fit through it begins at a seeded normal latent, tens of centimetres off the take (metres for a
take that travels). The encoder E is a denoiser (the teacher's architecture and, at the start, its weights): a
motion's normalised features x (B, F, 263) noised to step `ENCODER_T` with a seed's noise ε, and z the noise E
says is in it (`dno.prior.prior.encode`). At its init z is the teacher's estimate of ε: white, one standard
deviation, what the chain and DNO expect. With the prior and its student frozen it learns
1. on windows of the training takes (a fresh ε each), the prior's loss terms between the chain's motion of
   z = E(x, ε) and x (the chain differentiable, as DNO runs through it), while z stays white (DNO's own
   decorrelation R, `w_decorr`) at one standard deviation (`w_std`): a latent whose frames correlate is what DNO's
   regulariser (λ_decorr 1e3) first tears apart, so a fit from it ends metres off;
2. on the chain's own motions x = decode(z) of fresh normal latents, E(x, z) ≈ z (`w_cycle`): a noise that is
   already the right one is kept.
Resumable in the run folder (`last.pt` every `save_every` steps, the held-out error in `log.txt`). `--ship OUT`
writes the EMA encoder, fp16, tagged with the student it was trained for (`fingerprint`): `load_prior()`
attaches `assets/student_encoder.pt` to the shipped prior only when it matches the shipped student.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from dno.optim.optimize import decorrelation
from dno.prior.data import CACHE, WindowSampler, draw_windows, load_takes
from dno.prior.distill import (
    LossWeights,
    attach_student,
    distill_losses,
    latents,
    lr_at,
    parse_run,
    student_step,
)
from dno.prior.model import Denoiser
from dno.prior.prior import (
    ENCODER_T,
    Prior,
    denoiser_of,
    encode,
    encoder_of,
    fingerprint,
    load_prior,
    save_atomic,
    weights_of,
)

ENCODER_SEED = 2 * 10**6  # the cycle term's latents: never a pair's (distill.PAIR_SEED) nor bench.prior's seeds


@dataclass(frozen=True)
class EncoderConfig(LossWeights):
    """Settings of one encoder run (defaults: the recipe in assets/MODEL_CARD.md)."""

    w_contact_still: float = 0.0  # (LossWeights') the target is real motion, whose contacts are its own
    w_cycle: float = 1.0  # E(decode(z), z) against z, a feature MSE (z's units: one standard deviation)
    w_decorr: float = 1e4  # DNO's decorrelation R of E(x, ε) (noise: R ~ 1e-5; a fitted latent's < 1e-6)
    w_std: float = 1.0  # (std of E(x, ε) per window - 1)²
    steps: int = 1500
    stop_at: int = 0  # > 0: end at this step (the lr schedule still spans `steps`)
    batch: int = 8  # windows of the training takes a step (one length, 40 to max_frames frames)
    max_frames: int = 196
    cycle_batch: int = 4  # fresh latents a step, at the batch's length
    lr: float = 2e-4
    warmup: int = 50
    weight_decay: float = 0.01
    ema: float = 0.995
    save_every: int = 25
    val_every: int = 100
    val_windows: int = 16  # held-out windows of val_frames frames of the validation takes (seed 0)
    val_frames: int = 120
    seed: int = 0


def chain(prior: Prior, z: torch.Tensor) -> torch.Tensor:
    """The student's chain on z (differentiable; the prior's own `decode(z, student=True)`)."""
    return prior.decode(z, student=True)


def encoder_losses(prior: Prior, encoder: torch.nn.Module, x: torch.Tensor, noise: torch.Tensor, z: torch.Tensor,
                   cfg: EncoderConfig) -> dict[str, torch.Tensor]:
    """The loss terms of real windows x with their noise, and of fresh latents z (all normalised, one length)."""
    z_real = encode(encoder, x, noise)
    terms = distill_losses(prior, chain(prior, z_real), x, cfg)
    terms["decorr"] = cfg.w_decorr * decorrelation(z_real).mean()
    terms["std"] = cfg.w_std * (z_real.flatten(1).std(dim=1) - 1).square().mean()
    with torch.no_grad():
        made = chain(prior, z)
    terms["cycle"] = cfg.w_cycle * (encode(encoder, made, z) - z).square().mean()
    terms["total"] = terms["total"] + terms["decorr"] + terms["std"] + terms["cycle"]
    return terms


def validation_windows(cache: Path, n: int, frames: int = 120) -> torch.Tensor:
    """n windows of `frames` frames of the validation takes (seed 0), normalised later by the prior."""
    takes = load_takes("val", cache)
    feats, _ = draw_windows(takes.features, takes.lengths(), n, frames, np.random.default_rng(0))
    return torch.from_numpy(feats)


def validation_error(prior: Prior, encoder: torch.nn.Module, windows: torch.Tensor) -> dict:
    """The mean joint distance (cm) of the chain's motion of E(x, ε) (seed 0) to held-out windows x, the latents'
    std and their decorrelation R (DNO's)."""
    with torch.no_grad():
        x = prior.normalize(windows)
        z = encode(encoder, x, latents(0, *x.shape[:2]))
        dist = (prior.to_joints(chain(prior, z)) - prior.to_joints(x)).norm(dim=-1).mean()
    return {"val_joint_cm": round(float(dist) * 100, 3), "val_z_std": round(float(z.std()), 3),
            "val_decorr": float(f"{float(decorrelation(z).mean()):.3g}")}


def train_encoder(run_dir: Path, prior: Prior, cfg: EncoderConfig, log, cache: Path = CACHE) -> Denoiser:
    """Train (or resume) the encoder in run_dir until cfg.steps (or stop_at); returns its EMA."""
    if prior.student is None:
        raise ValueError("this prior has no student to encode for; attach one (`--student`)")
    prior.model.requires_grad_(False)
    prior.student.requires_grad_(False)
    encoder = copy.deepcopy(prior.model).train().requires_grad_(True)
    ema = copy.deepcopy(prior.model).eval().requires_grad_(False)
    opt = torch.optim.AdamW(encoder.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    step, elapsed, history = 0, 0.0, []
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt, student_id = run_dir / "last.pt", fingerprint(prior.student)
    if ckpt.exists():
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        if state["student_fingerprint"] != student_id:
            raise ValueError(f"{ckpt} trained an encoder for another student ({state['student_fingerprint']}); "
                             f"start a new --run-dir for this one ({student_id})")
        encoder.load_state_dict(state["encoder"])
        ema.load_state_dict(state["ema"])
        opt.load_state_dict(state["opt"])
        step, elapsed, history = state["step"], state["elapsed"], state["log"]
    takes = load_takes("train", cache)
    val = validation_windows(cache, cfg.val_windows, cfg.val_frames)
    if step == 0:
        log(f"start: {json.dumps(validation_error(prior, ema, val))} (the teacher's call at step {ENCODER_T})")
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    t0, elapsed0 = time.time(), elapsed
    sampler = WindowSampler(takes, max_frames=cfg.max_frames)
    while step < end:
        sampler.rng = np.random.default_rng(cfg.seed * 1000 + step)  # a resumed run draws the same batches
        feats, _ = sampler.draw(cfg.batch)
        x = prior.normalize(torch.from_numpy(feats))
        drawn = latents(ENCODER_SEED + cfg.seed * 10**5 + step, cfg.batch + cfg.cycle_batch, x.shape[1])
        terms = encoder_losses(prior, encoder, x, drawn[: len(x)], drawn[len(x):], cfg)
        student_step(SimpleNamespace(student=encoder, ema=ema, opt=opt), terms["total"], lr_at(step, cfg),
                     min(cfg.ema, (step + 1) / (step + 10)))
        step += 1
        history.append({"step": step, "frames": x.shape[1], **{k: round(float(v.detach()), 4)
                                                                  for k, v in terms.items()}})
        if step % cfg.val_every == 0 or step == end:
            history[-1].update(validation_error(prior, ema, val))
            log(json.dumps({**history[-1], "elapsed_s": round(elapsed0 + time.time() - t0)}))
        if step % cfg.save_every == 0 or step == end:
            save_atomic({"encoder": encoder.state_dict(), "ema": ema.state_dict(), "opt": opt.state_dict(),
                         "step": step, "elapsed": elapsed0 + time.time() - t0, "log": history,
                         "encoder_config": asdict(cfg), "model_config": ema.cfg.to_dict(),
                         "student_fingerprint": student_id, "encoder_t": ENCODER_T}, ckpt)
    return ema


def ship_encoder(source: Path, out: Path) -> None:
    """The EMA encoder of a run's `last.pt` alone to out, fp16, with its student's fingerprint and its config."""
    state = torch.load(source, map_location="cpu", weights_only=False)
    ema = denoiser_of(state["model_config"], state["ema"])
    save_atomic({"model_config": ema.cfg.to_dict(), "encoder": weights_of(ema), "encoder_t": ENCODER_T,
                 "student_fingerprint": state["student_fingerprint"], "step": state["step"],
                 "train_seconds": round(state["elapsed"], 1), "encoder_config": state["encoder_config"]}, out)


def attach_encoder(prior: Prior, path: Path | str) -> Prior:
    """The prior with the encoder of `path` (a `ship_encoder` file) as `prior.student_encoder`, float32, eval
    mode; a ValueError when it was trained for another student than the prior's."""
    prior.student_encoder = encoder_of(torch.load(path, map_location="cpu", weights_only=False), prior.student,
                                       str(path))
    return prior


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Train an encoder of motion into the student chain's latents.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/encoder"), help="run folder (resumes)")
    ap.add_argument("--prior", type=Path, default=None, help="prior file (default assets/prior.pt and its student)")
    ap.add_argument("--student", type=Path, default=None,
                    help="the student to encode for (any file `dno.prior.distill.attach_student` reads; default: "
                         "the prior's own)")
    ap.add_argument("--cache", type=Path, default=CACHE, help="preprocessed takes (python -m dno.prior.data --build)")
    ap.add_argument("--ship", type=Path, default=None, metavar="OUT",
                    help="write the run's EMA encoder here (fp16) when done (assets/student_encoder.pt)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (one core: the others are shared)")
    args, cfg, log = parse_run(ap, EncoderConfig, argv)
    prior = load_prior(args.prior)
    if args.student is not None:
        attach_student(prior, args.student)
    log(f"config {json.dumps(asdict(cfg))}")
    train_encoder(args.run_dir, prior, cfg, log, args.cache)
    if args.ship:
        ship_encoder(args.run_dir / "last.pt", args.ship)
        log(f"wrote {args.ship}")


if __name__ == "__main__":
    main()
