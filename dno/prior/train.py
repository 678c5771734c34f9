"""Train the motion prior: `python -m dno.prior.train [--run-dir runs/prior] [--steps N] [--tiny]`.

x0-prediction with a feature MSE plus geometric losses on the recovered joints (positions,
velocities, accelerations, foot contact), each expressed in a unit where it matters (see
`TrainConfig`). EMA weights, a checkpoint every `save_every` steps and resume from the run folder.
Under `torchrun --nproc_per_node N` it trains with DistributedDataParallel over gloo.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from dno.evaluation.metrics import LOCOMOTION_SPEED, TOES
from dno.motion.representation import SLICES
from dno.motion.skeleton import FOOT_JOINTS, FPS
from dno.prior.data import CACHE, Takes, WindowSampler, load_takes
from dno.prior.diffusion import ALPHA_BAR, NUM_TRAIN_STEPS, q_sample, shifted_steps
from dno.prior.model import CONDITIONINGS, Denoiser, ModelConfig, with_labels, with_studios
from dno.prior.prior import Prior, bias_scale, feature_stats, load_prior, rescaled, save_atomic, weights_of


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 12000
    batch: int = 32
    lr: float = 4e-4
    warmup: int = 500
    weight_decay: float = 0.01
    ema: float = 0.999
    seed: int = 0
    save_every: int = 250
    # Geometric losses are MSEs of the recovered joints in a stated unit: a 5 cm position error,
    # a 1 cm/frame velocity error or a 0.5 cm/frame^2 acceleration error costs as much as a
    # one-standard-deviation feature error.
    pos_unit: float = 0.05
    vel_unit: float = 0.01
    acc_unit: float = 0.005
    w_pos: float = 1.0
    w_vel: float = 1.0
    w_acc: float = 1.0
    w_foot: float = 1.0
    # The height of the feet (ankles and toes) in units of vel_unit (1 cm): a lifted toe is a few
    # centimetres, which the position term (5 cm units, all joints) hardly sees.
    w_foot_y: float = 0.0
    max_frames: int = 196
    stop_at: int = 0  # > 0: end the run at this step (the lr schedule still spans `steps`)
    # > 0: Min-SNR-γ weighting (Hang et al. 2023; for x0 prediction the weight is min(SNR_t, γ), here
    # divided by γ so low-noise steps weigh 1): the noisiest steps, where the best x0 guess is a mean,
    # no longer dominate the loss. 0: every step weighs the same.
    snr_gamma: float = 0.0
    # With snr_gamma > 0, SNR below this floor counts as the floor (Salimans & Ho's truncated SNR):
    # the noisiest steps keep weight floor / γ instead of ~0, so the model still learns to start.
    snr_floor: float = 0.0
    # The geometric terms weigh alpha_bar_t ** p per sample (p = 0, the shipped recipe: every step
    # the same). Near pure noise the recovered joints are a guess whose root path, integrated from
    # guessed velocities, is metres off: there the position term is ~150x its low-noise value.
    geo_signal_power: float = 0.0
    # > 1: diffusion steps are drawn from the cosine schedule with SNR / train_step_shift² (as
    # `ddim_timesteps(shift=)` spaces sampling), so the low-SNR steps where a sample picks its mode
    # are trained more often. 1: uniform over the 1,000 steps.
    train_step_shift: float = 1.0
    # > 0: a window whose total loss is above this counts as this (its terms scaled down by a detached
    # factor), so a few windows unlike the rest (other studios' spins and jumps, whose root paths cost
    # 2x) cannot set the direction of a clipped gradient step. 0: every window at its own loss.
    window_cap: float = 0.0
    # > 0: a foot the model's own prediction marks in contact does not move (`contact_still`, 1 cm/frame units,
    # weighed as the geometric terms and by alpha_bar_t): the distilled student's contact-consistency term.
    w_contact_still: float = 0.0
    # > 0: while the body travels one toe stands (`stance`, 0.1 m/s units, weighed by alpha_bar_t and as the
    # geometric terms; a batch-wide ratio, so window_cap does not scale it): a nearly clean window's motion does not
    # glide.
    w_stance: float = 0.0
    # The label embeddings' (content, style, studio) lr as a multiple of lr. A fine-tune's new label starts as
    # another's row and, at a fine-tune's lr, Adam moves it ~lr a step: 1,000 steps at 3e-5 left a new label 0.01
    # from the dropped token, whose rows are ~20 apart, so its takes trained the unconditional model.
    embed_lr_scale: float = 1.0


def losses(model: torch.nn.Module, prior: Prior, x0: torch.Tensor, content: torch.Tensor, style: torch.Tensor,
           cfg: TrainConfig, gen: torch.Generator, studio: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Loss terms for one batch x0 (B, F, 263) of normalised features; studio (B,): the takes' studio labels
    (`Takes.studio`), which a model with studios drops on their own (`ModelConfig.studio_drop`)."""
    b = x0.shape[0]
    if cfg.train_step_shift > 1:
        t = shifted_steps(torch.rand(b, generator=gen, dtype=torch.float64), cfg.train_step_shift)
    else:
        t = torch.randint(0, NUM_TRAIN_STEPS, (b,), generator=gen)
    noise = torch.randn(x0.shape, generator=gen)
    mc = model_cfg(model)
    drop = torch.rand(b, generator=gen) < mc.cond_drop
    content, style = content.masked_fill(drop, 0), style.masked_fill(drop, 0)
    labels = (content, style)
    if mc.num_studio and studio is not None:
        labels += (studio.masked_fill(torch.rand(b, generator=gen) < mc.studio_drop, 0),)
    pred = model(q_sample(x0, t, noise), t, *labels)
    w = snr_weights(t, cfg.snr_gamma, cfg.snr_floor)  # (B,)
    w_geo = w * ALPHA_BAR[t].float() ** cfg.geo_signal_power

    out = {"feat": weighted((pred - x0).square(), w, per_sample=True)}
    terms, vp = joint_terms(prior, pred, x0, cfg, cfg, w_geo, per_sample=True)
    out.update(terms)
    if cfg.w_contact_still > 0:  # weighed by the signal level too: near pure noise the predicted contacts are a guess
        out["contact_still"] = (cfg.w_contact_still * contact_still(prior, pred, vp, per_sample=True) * w_geo
                                * ALPHA_BAR[t].float())
    if cfg.window_cap > 0:
        scale = (cfg.window_cap / sum(out.values()).detach().clamp(min=1e-12)).clamp(max=1.0)
        out = {k: v * scale for k, v in out.items()}
    out = {k: v.mean() for k, v in out.items()}
    if cfg.w_stance > 0:
        out["stance"] = cfg.w_stance * stance(vp, w_geo * ALPHA_BAR[t].float())
    out["total"] = sum(out.values())
    return out


def weighted(x: torch.Tensor, weight: torch.Tensor | None, per_sample: bool = False) -> torch.Tensor:
    """The mean over samples of x's per-sample means (B, ...), each weighed by weight (B,) (None: 1); with
    per_sample, those weighed means (B,) themselves."""
    means = x.flatten(1).mean(1)
    means = means if weight is None else means * weight
    return means if per_sample else means.mean()


def joint_terms(prior: Prior, pred: torch.Tensor, target: torch.Tensor, weights, units,
                weight: torch.Tensor | None = None,
                per_sample: bool = False) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """The geometric loss terms between normalised features pred and target (B, F, 263): joint positions,
    velocities, accelerations, the feet's speed where target marks contact and (w_foot_y > 0) their
    height, each an MSE in its unit (`weights`: w_* fields, `units`: *_unit fields, as TrainConfig),
    per sample weighed by weight (B,); with per_sample each term is per sample (B,). Also returns pred's joint
    velocities (B, F-1, 22, 3)."""
    def mse(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return weighted((a - b).square(), weight, per_sample)

    jp, jt = prior.to_joints(pred), prior.to_joints(target)  # (B, F, 22, 3)
    vp, vt = jp[:, 1:] - jp[:, :-1], jt[:, 1:] - jt[:, :-1]
    out = {"pos": weights.w_pos * mse(jp, jt) / units.pos_unit**2,
           "vel": weights.w_vel * mse(vp, vt) / units.vel_unit**2,
           "acc": weights.w_acc * mse(vp[:, 1:] - vp[:, :-1], vt[:, 1:] - vt[:, :-1]) / units.acc_unit**2}
    contact = prior.denormalize(target)[:, :-1, SLICES["contact"]] > 0.5  # (B, F-1, 4)
    feet = list(FOOT_JOINTS)
    out["foot"] = weights.w_foot * weighted(vp[:, :, feet].square().sum(-1) * contact, weight,
                                                per_sample) / units.vel_unit**2
    if weights.w_foot_y > 0:
        out["foot_y"] = weights.w_foot_y * mse(jp[..., feet, 1], jt[..., feet, 1]) / units.vel_unit**2
    return out, vp


def contact_still(prior: Prior, x: torch.Tensor, vel: torch.Tensor | None = None,
                  per_sample: bool = False) -> torch.Tensor:
    """The feet's mean squared speed where x (B, F, 263) itself marks contact, in 1 cm/frame units (per
    sample (B,) with per_sample); vel: x's joint velocities (B, F-1, 22, 3) when already at hand. The contact
    flags are detached (clamped to [0, 1]): a model cannot dodge the term by marking no contact."""
    if vel is None:
        joints = prior.to_joints(x)
        vel = joints[:, 1:] - joints[:, :-1]
    own_contact = prior.denormalize(x)[:, :-1, SLICES["contact"]].detach().clamp(0, 1)
    foot_speed2 = vel[:, :, list(FOOT_JOINTS)].square().sum(-1)  # (B, F-1, 4)
    return weighted(foot_speed2 * own_contact, None, per_sample) / TrainConfig.vel_unit**2


STANCE_SOFTMIN = 0.05  # m/s: the temperature of the stance term's soft minimum over the two toes


def stance(vel: torch.Tensor, weight: torch.Tensor | None = None, fps: float = FPS) -> torch.Tensor:
    """While the body travels, one foot stands: the slower toe's horizontal speed (a soft minimum over the
    two), in 0.1 m/s units, over the transitions of joint velocities vel (B, F-1, 22, 3; metres per frame)
    whose root (pelvis) travels over the floor, each weighed by a ramp of the root's speed from
    LOCOMOTION_SPEED / 2 (0) to LOCOMOTION_SPEED (1) and by its sample's weight (B,) (None: 1); 0 when none
    travels. A walk or a run that glides moves both toes at about the root's speed; real ones keep one
    nearly still (a few cm/s). The ramp is detached: a model cannot dodge the term by slowing the root."""
    speed = (vel[..., [0, 2]] * fps).square().sum(-1).add(1e-8).sqrt()  # (B, F-1, 22) horizontal speeds
    gate = (speed[..., 0].detach() / LOCOMOTION_SPEED * 2 - 1).clamp(0, 1)
    slower = -STANCE_SOFTMIN * torch.logsumexp(-speed[..., TOES] / STANCE_SOFTMIN, dim=-1)
    per_sample = (gate * slower).sum(1) * (1.0 if weight is None else weight)
    return per_sample.sum() / gate.sum().clamp(min=1.0) / 0.1


def snr_weights(t: torch.Tensor, gamma: float, floor: float = 0.0) -> torch.Tensor:
    """Per-sample loss weights (B,) of diffusion steps t (B,): clamp(SNR_t, floor, γ) / γ, or ones when γ <= 0."""
    if gamma <= 0:
        return torch.ones(t.shape, dtype=torch.float32)
    ab = ALPHA_BAR[t]
    return ((ab / (1 - ab)).clamp(min=floor, max=gamma) / gamma).float()


def labels_of(init: Prior, takes: Takes) -> Prior:
    """The init prior for training on takes whose labels extend its own (`dno.prior.data.extend_cache
    --label`): the new labels added to its model (`with_labels`) and names; an error if they disagree."""
    for kind, have, want in (("content", init.content_names, takes.content_names),
                             ("style", init.style_names, takes.style_names)):
        if list(want[: len(have)]) != list(have):
            raise ValueError(f"the cache's {kind} labels {want} do not extend the init prior's {have}; "
                             f"build the cache from the init's own (python -m dno.prior.data --extend ...)")
    if (len(takes.content_names), len(takes.style_names)) == (len(init.content_names), len(init.style_names)):
        return init
    return replace(init, model=with_labels(init.model, len(takes.content_names), len(takes.style_names)),
                   content_names=list(takes.content_names), style_names=list(takes.style_names))


LABEL_EMBEDDINGS = ("content.weight", "style.weight", "studio.weight")


def param_groups(model: torch.nn.Module, embed_lr_scale: float) -> list[dict]:
    """The optimiser's parameter groups: the label embeddings at `embed_lr_scale` times the lr, the rest at
    the lr (each group's `lr_scale`)."""
    named = list(model.named_parameters())
    if embed_lr_scale == 1.0:  # one group, as runs before the option had (so they resume)
        return [{"params": [p for _, p in named], "lr_scale": 1.0}]
    embed = [p for n, p in named if n in LABEL_EMBEDDINGS]
    rest = [p for n, p in named if n not in LABEL_EMBEDDINGS]
    return [g for g in ({"params": rest, "lr_scale": 1.0}, {"params": embed, "lr_scale": embed_lr_scale})
            if g["params"]]


def model_cfg(model: torch.nn.Module) -> ModelConfig:
    return (model.module if hasattr(model, "module") else model).cfg


def _lr(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    frac = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(frac, 1.0))))


REWARM = 50  # steps of linear lr warm-up after resuming from a kept snapshot (its Adam moments start again)
KEPT_LOG_EVERY = 50  # a kept snapshot's log holds every this-many-th step


def _save(path: Path, model, ema, opt, step: int, cfg: TrainConfig, prior: Prior, log: list, elapsed: float,
          fine_tune: bool, keep: Path | None = None) -> None:
    state = {"model": model.state_dict(), "ema": ema.state_dict(), "step": step, "elapsed": elapsed,
             "fine_tune": fine_tune, "train_config": asdict(cfg), "model_config": ema.cfg.to_dict(),
             "mean": prior.mean, "std": prior.std, "offsets": prior.offsets, "content_names": prior.content_names,
             "style_names": prior.style_names}
    save_atomic({**state, "opt": opt.state_dict(), "log": log}, path)
    if keep is not None:
        keep.parent.mkdir(parents=True, exist_ok=True)
        thinned = [r for r in log if r["step"] % KEPT_LOG_EVERY == 0]
        save_atomic({**state, "model": weights_of(model), "ema": weights_of(ema), "kept": True, "log": thinned}, keep)


def _resume_state(ckpt: Path, keep: Path | None) -> dict | None:
    """The run's last.pt, else (a new machine: runs/ is gone) the kept snapshot, else None (a new run)."""
    for path in (ckpt, keep):
        if path is not None and path.exists():
            return torch.load(path, map_location="cpu", weights_only=False)
    return None


def train(run: Path, cfg: TrainConfig, mcfg: ModelConfig, takes: Takes, progress: bool = True,
          init: Prior | None = None, feat_bias: float = 1.0, cond_drop: float | None = None,
          keep: Path | None = None) -> Prior:
    """Train (or resume) in `run`; returns the EMA prior. Distributed when WORLD_SIZE > 1.

    `init`: a fresh run starts from these weights (model and EMA) and statistics, with a new
    optimiser and step 0: a fine-tuning phase. A run that has a checkpoint resumes it instead.
    `feat_bias`: a new run's normalisation (`dno.prior.prior.feature_stats`); with `init`, the init's
    statistics and weights are rescaled to it (`dno.prior.prior.rescaled`) from the bias they had.
    `cond_drop`: with `init`, the fine-tune's label dropout instead of the init's (a new run takes mcfg's).
    `keep`: beside every checkpoint, a compact snapshot here (fp16 weights and EMA, no optimiser state, a thinned
    log) meant to be committed, so a training of many sittings outlasts the machine: without last.pt the run
    resumes from it, with new Adam moments and `REWARM` steps of warm-up.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    torch.manual_seed(cfg.seed)
    run.mkdir(parents=True, exist_ok=True)
    ckpt, step, log, elapsed = run / "last.pt", 0, [], 0.0
    state = _resume_state(ckpt, keep)
    # A fine-tune's EMA starts from averaged weights, so it does not warm up; the checkpoint keeps
    # that (checkpoints from before the flag: whether --init is given again).
    fine_tune = state.get("fine_tune", init is not None) if state else init is not None
    # The architecture: a resumed run's own, else the init's, else mcfg.
    ema = Denoiser(ModelConfig.from_dict(state["model_config"]) if state else init.model.cfg if init else mcfg)
    if state:
        mean, std = state["mean"].numpy(), state["std"].numpy()
    elif init:
        if feat_bias != 1.0:
            init = rescaled(init, bias_scale(feat_bias))
        ema.load_state_dict(init.model.state_dict())
        if cond_drop is not None:
            ema.cfg = replace(ema.cfg, cond_drop=cond_drop)
        mean, std = init.mean.numpy(), init.std.numpy()
    else:
        mean, std = feature_stats(takes.features, feat_bias)
    prior = Prior(ema, torch.from_numpy(mean), torch.from_numpy(std), takes.offsets, takes.content_names,
                  takes.style_names)
    model = copy.deepcopy(ema)
    opt = torch.optim.AdamW(param_groups(model, cfg.embed_lr_scale), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if state:
        model.load_state_dict(state["model"])  # a kept snapshot's fp16 weights are copied into the float32 ones
        ema.load_state_dict(state["ema"])
        if "opt" in state:
            opt.load_state_dict(state["opt"])
        step, log, elapsed = state["step"], state["log"], state.get("elapsed", 0.0)
    rewarm_from = step if state and "opt" not in state else None
    ema.requires_grad_(False)
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    sampler = WindowSampler(takes, seed=cfg.seed * 1000 + rank * 7919 + step)
    studios = takes.studio
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + rank * 7919 + step + 1)
    bar = tqdm(total=cfg.steps, initial=step, disable=not progress or rank != 0, desc="train", unit="step")
    t0 = time.time()
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    while step < end:
        feats, idx = sampler.draw(cfg.batch)
        x0 = prior.normalize(torch.from_numpy(feats))
        terms = losses(net, prior, x0, torch.from_numpy(takes.content[idx]), torch.from_numpy(takes.style[idx]), cfg,
                       gen, torch.from_numpy(studios[idx]))
        rewarm = 1.0 if rewarm_from is None else min(1.0, (step - rewarm_from + 1) / REWARM)
        for g in opt.param_groups:
            g["lr"] = _lr(step, cfg) * g["lr_scale"] * rewarm
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            decay = cfg.ema if fine_tune else min(cfg.ema, (step + 1) / (step + 10))
            for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                pe.lerp_(pm, 1 - decay)
        step += 1
        log.append({"step": step, **{k: round(float(v.detach()), 5) for k, v in terms.items()}})
        bar.update(1)
        bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items()})
        if rank == 0 and (step % cfg.save_every == 0 or step == end):
            _save(ckpt, model, ema, opt, step, cfg, prior, log, elapsed + time.time() - t0, fine_tune, keep)
    bar.close()
    if rank == 0:
        prior.info = {"train_steps": step, "train_seconds": round(elapsed + time.time() - t0, 1),
                      "train_config": asdict(cfg)}
    return prior


TINY = ModelConfig(width=32, layers=1, heads=2, ff=64, dropout=0.0)
SIZE_FIELDS = ("width", "layers", "heads", "ff")  # the ModelConfig fields --width etc. set


def content_repeats(items: list[str]) -> dict[str, int]:
    """`--content-repeat` items CONTENT=K → {content: K}."""
    out = {}
    for item in items:
        name, sep, count = item.partition("=")
        if not sep or not count.isdigit():
            raise SystemExit(f"--content-repeat takes CONTENT=K with a whole number K (e.g. walk=3), got {item!r}")
        out[name] = int(count)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Train the DNO Studio motion prior.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/prior"), help="run folder (resumes from last.pt)")
    ap.add_argument("--export", type=Path, default=None, help="write the EMA prior (fp16) here when done")
    ap.add_argument("--timestep-shift", type=float, default=1.0,
                    help="DDIM spacing shift the exported prior samples with (dno.prior.diffusion.ddim_timesteps)")
    ap.add_argument("--sample-steps", type=int, default=0,
                    help="DDIM steps the exported prior samples with (0: its ddim_steps, which DNO uses)")
    ap.add_argument("--foot-lock", action="store_true",
                    help="the exported prior's samples end with foot locking (dno.motion.footlock)")
    ap.add_argument("--cache", type=Path, default=CACHE, help="preprocessed takes (python -m dno.prior.data --build)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="also write a compact resumable snapshot here at every checkpoint (commit it: a new machine "
                         "resumes from it when the run folder is gone; e.g. assets/training/NAME.pt)")
    ap.add_argument("--init", type=Path, default=None,
                    help="start a new run from this prior's weights (a fine-tuning phase; ignored when resuming)")
    ap.add_argument("--feat-bias", type=float, default=1.0,
                    help="divide the std of the root and foot-contact features by this (HumanML3D: 5); with "
                         "--init, relative to the init's own normalisation (a new run only)")
    ap.add_argument("--tiny", action="store_true", help="a tiny model for smoke tests")
    ap.add_argument("--unconditional", action="store_true", help="no content/style labels")
    ap.add_argument("--conditioning", choices=CONDITIONINGS, default=ModelConfig.conditioning,
                    help="how the step and labels reach the transformer (dno.prior.model; a new run only)")
    ap.add_argument("--cond-drop", type=float, default=None,
                    help="classifier-free dropout probability of the labels (the unconditional model's share; "
                         f"default {ModelConfig.cond_drop}, or with --init the init's own)")
    ap.add_argument("--studios", action="store_true",
                    help="a studio label dropped on its own (Bandai 1, any other 2; dno.prior.model.with_studios): the "
                         "prior's unlabelled calls are Bandai's; with --init the init model is grown by it")
    ap.add_argument("--studio-spread", type=float, default=0.0,
                    help="with --studios and --init: the other studios' rows start this far from Bandai's (0: at it)")
    ap.add_argument("--contents", nargs="+", default=None,
                    help="train on the takes of these content labels only (e.g. walk: a specialist, for diagnosis)")
    ap.add_argument("--content-repeat", nargs="+", default=[], metavar="CONTENT=K",
                    help="draw the windows of these contents' takes K times as often (e.g. walk=3; pass the same "
                         "again when resuming)")
    for name in SIZE_FIELDS:
        ap.add_argument(f"--{name}", type=int, default=None, help=f"the denoiser's {name} (a new run only; default: "
                        f"{getattr(ModelConfig, name)}, the shipped size)")
    for f in fields(TrainConfig):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = ap.parse_args(argv)
    cfg = TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})
    takes = load_takes("train", args.cache)
    if args.contents:
        takes = takes.only(args.contents)
    if args.content_repeat:
        takes = takes.repeated(content_repeats(args.content_repeat))
    labels = {} if args.unconditional else {"num_content": len(takes.content_names),
                                             "num_style": len(takes.style_names)}
    base = TINY if args.tiny else ModelConfig()
    size = {k: getattr(args, k) for k in SIZE_FIELDS if getattr(args, k) is not None}
    mcfg = ModelConfig(**{**base.to_dict(), **labels, **size, "max_frames": cfg.max_frames,
                          "cond_drop": ModelConfig.cond_drop if args.cond_drop is None else args.cond_drop,
                          "conditioning": args.conditioning})
    # OMP_NUM_THREADS, when set, wins (two runs side by side on 2 cores: 1 thread each).
    world = int(os.environ.get("WORLD_SIZE", "1"))
    threads = int(os.environ.get("OMP_NUM_THREADS") or 0) or (os.cpu_count() or 2) // world
    torch.set_num_threads(max(1, threads))
    init = load_prior(args.init) if args.init else None
    if init is not None and labels:
        init = labels_of(init, takes)
    if args.studios:
        if init is not None:
            init = replace(init, model=with_studios(init.model, spread=args.studio_spread))
        mcfg = replace(mcfg, num_studio=2, default_studio=1)
    prior = train(args.run_dir, cfg, mcfg, takes, init=init, feat_bias=args.feat_bias, cond_drop=args.cond_drop,
                  keep=args.keep)
    if args.export and int(os.environ.get("RANK", "0")) == 0:
        prior.timestep_shift = args.timestep_shift
        prior.sample_steps = args.sample_steps
        prior.foot_lock = args.foot_lock
        prior.save(args.export)
        print(f"wrote {args.export}")
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
