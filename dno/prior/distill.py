"""Distil the prior's sampler into one denoiser call: `python -m dno.prior.distill --run-dir runs/student`.

The teacher is a prior's own sampler (by default the shipped one: 20 DDIM steps with timestep shift 2,
unconditional, then foot locking). The student has the teacher's architecture, starts from its
weights and is called once, at a fixed diffusion step (`student_t`, the noisiest by default), on the
same latent: student(z) ≈ sampler(z) (direct distillation of a deterministic chain, Luhman & Luhman
2021). Two phases, both resumable in the run folder:
1. pairs: seeded latents z through the teacher, cached as chunks `pairs/chunk_K.npz` of one window
   length each (the chain's output and its foot-locked version, normalised, fp16; z is re-drawn from
   the chunk's seed). The last `val_chunks` chunks are held out.
2. train: the prior's loss terms (features, recovered joint positions, velocities, accelerations, foot
   velocity at the target's contacts, foot height) between student(z) and the target, plus a contact
   consistency term: a foot the student itself marks in contact does not move. EMA weights, a
   checkpoint every `save_every` steps (`last.pt`), fp16 EMA snapshots every `snapshot_every` steps,
   the held-out error in `log.txt`.
`--export PATH` writes the teacher prior with the student's EMA weights inside (`Prior.student`).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from dno.evaluation.metrics import KINETIC_WINDOW
from dno.motion.representation import FEATURE_DIM, joints_to_features
from dno.motion.skeleton import FPS
from dno.prior.diffusion import ddim_sample, ddim_timesteps
from dno.prior.model import Denoiser
from dno.prior.prior import (
    Prior,
    fingerprint,
    load_prior,
    save_atomic,
    student_chain,
    student_of,
    student_state,
)
from dno.prior.train import TrainConfig, contact_still, joint_terms, stance

PAIR_SEED = 10**6  # chunk k's latents are drawn with seed PAIR_SEED + k: never bench.prior's seeds (1000 s + b)
TARGETS = ("locked", "chain")
FINE_TUNE_CONFIGS = ("dmd_config", "adversarial_config")  # what dno.prior.finetune's snapshots say made them


@dataclass(frozen=True)
class LossWeights:
    """A student's loss terms, in the prior's units (dno.prior.train.TrainConfig)."""

    w_pos: float = 1.0
    w_vel: float = 1.0
    w_acc: float = 1.0
    w_foot: float = 1.0
    w_foot_y: float = 1.0
    w_contact_still: float = 1.0  # a foot the student marks in contact does not move (1 cm/frame units)
    # each joint's motion energy as the target's (`kinetic_profile`: the quantities of FID_k, per sample): the
    # regression's mean of what the chain makes of nearby latents moves less than any of them
    w_kinetic: float = 0.0
    w_kinetic_jerk: float = 0.0  # the same for each joint's mean jerk (m/s³: `metrics.jitter`'s, per joint)
    w_stance: float = 0.0  # while the body travels one toe stands (`dno.prior.train.stance`, 0.1 m/s units)


@dataclass(frozen=True)
class DistillConfig(LossWeights):
    """Settings of one distillation run (defaults: the recipe in assets/MODEL_CARD.md's first phase)."""

    # pairs
    pairs: int = 1280  # latents through the teacher, validation chunks included
    pair_batch: int = 32  # latents per chunk (one window length each)
    lengths: tuple[int, ...] = (120, 160, 120, 196)  # chunk k has lengths[k % len] frames
    val_chunks: int = 2  # the last chunks, held out for the validation error
    teacher_steps: int = 20
    teacher_shift: float = 2.0
    labels: bool = False  # each chunk drawn with one random (content, style) and classifier-free guidance
    guidance: float = 2.0
    # training
    target: str = "locked"  # "locked": the sampler's foot-locked output as features; "chain": the chain's own
    student_t: int = 999  # the diffusion step the student is called at
    refine_t: int = 0  # > 0: train the two-call chain (the teacher's call at refine_t after the student's)
    steps: int = 1600
    stop_at: int = 0  # > 0: end at this step (the lr schedule still spans `steps`)
    batch: int = 16
    lr: float = 2e-4
    warmup: int = 50
    weight_decay: float = 0.01
    ema: float = 0.995
    save_every: int = 25
    snapshot_every: int = 100
    seed: int = 0

    def __post_init__(self):
        if self.target not in TARGETS:
            raise ValueError(f"unknown target '{self.target}'; choose one of {TARGETS}")
        if self.pairs // self.pair_batch <= self.val_chunks:
            raise ValueError(f"{self.pairs} pairs in chunks of {self.pair_batch} leave no training chunk "
                             f"after {self.val_chunks} validation chunks; raise --pairs")

    @property
    def chunks(self) -> int:
        return self.pairs // self.pair_batch


UNITS = TrainConfig()  # pos_unit, vel_unit, acc_unit


# --- phase 1: pairs ------------------------------------------------------------------------------

def latents(seed: int, n: int, frames: int) -> torch.Tensor:
    """The seeded latents z (n, frames, 263) of one chunk, as `Prior.sample_features` draws them."""
    return torch.randn(n, frames, FEATURE_DIM, generator=torch.Generator().manual_seed(seed))


def chunk_labels(teacher: Prior, cfg: DistillConfig, k: int) -> tuple[int, int]:
    """(content, style) label indices of chunk k: 0, 0 (none) unless cfg.labels."""
    if not cfg.labels or not teacher.content_names:
        return 0, 0
    rng = np.random.default_rng(PAIR_SEED + k)
    return int(rng.integers(1, len(teacher.content_names) + 1)), int(rng.integers(1, len(teacher.style_names) + 1))


def teacher_chunk(teacher: Prior, cfg: DistillConfig, k: int) -> dict[str, np.ndarray]:
    """Chunk k: the teacher's chain (n, F, 263) and its foot-locked motion's features, normalised."""
    frames = cfg.lengths[k % len(cfg.lengths)]
    z = latents(PAIR_SEED + k, cfg.pair_batch, frames)
    content, style = chunk_labels(teacher, cfg, k)
    cond = {"content": content, "style": style} if content else {}
    denoise = teacher.denoiser(guidance=cfg.guidance, **cond)
    with torch.no_grad():
        chain = ddim_sample(denoise, z, ddim_timesteps(cfg.teacher_steps, shift=cfg.teacher_shift))
    locked = teacher.joints_of(chain, foot_lock=True)
    locked_x = teacher.normalize(torch.from_numpy(np.stack([joints_to_features(j, teacher.offsets) for j in locked])))
    labels = np.full(cfg.pair_batch, content), np.full(cfg.pair_batch, style)
    return {"seed": np.int64(PAIR_SEED + k), "chain": chain.half().numpy(), "locked": locked_x.half().numpy(),
            "content": labels[0], "style": labels[1]}


def make_pairs(run: Path, teacher: Prior, cfg: DistillConfig, log, shard: tuple[int, int] = (0, 1)) -> None:
    """Write the chunks that are missing (each file is complete or absent: written then renamed); with
    shard (i, n) only the chunks k with k % n == i, so n processes can share the work."""
    folder = run / "pairs"
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(shard[0], cfg.chunks, shard[1]):
        path = folder / f"chunk_{k:04d}.npz"
        if path.exists():
            continue
        start = time.time()
        tmp = folder / f"chunk_{k:04d}.tmp.npz"
        np.savez(tmp, **teacher_chunk(teacher, cfg, k))
        os.replace(tmp, path)
        log(f"pairs chunk {k + 1}/{cfg.chunks} ({cfg.lengths[k % len(cfg.lengths)]} frames) "
            f"in {time.time() - start:.1f} s")


@dataclass
class PairSet:
    """Pairs of one window length: z (N, F, 263) float32, target (N, F, 263) fp16, labels (N,)."""

    z: torch.Tensor
    target: torch.Tensor
    content: torch.Tensor
    style: torch.Tensor


def load_pairs(run: Path, cfg: DistillConfig, chunk_ids: range) -> dict[int, PairSet]:
    """The chunks `chunk_ids` grouped by window length."""
    groups: dict[int, list[dict]] = {}
    for k in chunk_ids:
        path = run / "pairs" / f"chunk_{k:04d}.npz"
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing; run `python -m dno.prior.distill --phase pairs` first")
        with np.load(path) as f:
            item = {name: f[name] for name in ("seed", cfg.target, "content", "style")}
        groups.setdefault(item[cfg.target].shape[1], []).append(item)
    out = {}
    for frames, items in groups.items():
        z = torch.cat([latents(int(i["seed"]), len(i[cfg.target]), frames) for i in items])
        out[frames] = PairSet(z, torch.from_numpy(np.concatenate([i[cfg.target] for i in items])),
                              torch.from_numpy(np.concatenate([i["content"] for i in items])).long(),
                              torch.from_numpy(np.concatenate([i["style"] for i in items])).long())
    return out


# --- phase 2: training ---------------------------------------------------------------------------

def student_call(student: torch.nn.Module, z: torch.Tensor, t: int, content: torch.Tensor | None = None,
                 style: torch.Tensor | None = None) -> torch.Tensor:
    """The student's one call: z (B, F, 263) → normalised x0 (B, F, 263)."""
    tt = torch.full((z.shape[0],), t, dtype=torch.long)
    return student(z, tt, content, style)


def chain_call(teacher: Prior, student: torch.nn.Module, z: torch.Tensor, cfg: DistillConfig,
               content: torch.Tensor | None = None, style: torch.Tensor | None = None) -> torch.Tensor:
    """The student's chain on z (B, F, 263): its call, then with cfg.refine_t the frozen teacher's call at
    that step on the student's motion noised back along z (`Prior.student_refine_t`), differentiable."""
    def net(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return (student if int(t[0]) == cfg.student_t else teacher.model)(x, t, content, style)

    return ddim_sample(net, z, student_chain(cfg.student_t, cfg.refine_t))


def distill_losses(prior: Prior, pred: torch.Tensor, target: torch.Tensor,
                   cfg: DistillConfig) -> dict[str, torch.Tensor]:
    """Loss terms between the student's output and the target, both (B, F, 263) normalised."""
    out = {"feat": (pred - target).square().mean()}
    terms, vp = joint_terms(prior, pred, target, cfg, UNITS)
    out.update(terms)
    out["contact_still"] = cfg.w_contact_still * contact_still(prior, pred, vp)
    if cfg.w_kinetic > 0 or cfg.w_kinetic_jerk > 0:
        kp, kt = kinetic_profile(prior.to_joints(pred)), kinetic_profile(prior.to_joints(target))
        err = ((kp - kt) / KINETIC_UNITS).square().mean((0, 1))  # (4,): per quantity
        out["kinetic"] = cfg.w_kinetic * err[:3].sum() / 3 + cfg.w_kinetic_jerk * err[3]
    if cfg.w_stance > 0:
        out["stance"] = cfg.w_stance * stance(vp)
    out["total"] = sum(out.values())
    return out


KINETIC_UNITS = torch.tensor([0.1, 0.1, 1.0, 10.0])  # m/s, m/s, m/s², m/s³: the kinetic term's units


def kinetic_profile(joints: torch.Tensor, fps: float = FPS, half: int = KINETIC_WINDOW) -> torch.Tensor:
    """(B, 22, 4) of joints (B, F, 22, 3), F >= 4, differentiable: per joint the RMS horizontal speed, the
    RMS vertical speed (m/s), the mean acceleration magnitude (m/s²), velocities and accelerations smoothed
    over ±half frames as `dno.evaluation.metrics.kinetic_features` does (its energies are 0.5 x the squared
    speeds), and the mean jerk magnitude (m/s³, unsmoothed, as `metrics.jitter`). Speeds rather than energies:
    they stay in one range from a still pose to a sprint."""
    def smooth(a: torch.Tensor) -> torch.Tensor:  # centred moving average along frames, truncated at the ends
        b, f = a.shape[:2]
        flat = a.reshape(b, f, -1).transpose(1, 2)
        out = torch.nn.functional.avg_pool1d(flat, 2 * half + 1, stride=1, padding=half, count_include_pad=False)
        return out.transpose(1, 2).reshape(a.shape)

    d1 = joints[:, 1:] - joints[:, :-1]
    d2 = d1[:, 1:] - d1[:, :-1]
    v, a = smooth(d1 * fps), smooth(d2 * fps**2)
    horizontal = (v[..., 0].square() + v[..., 2].square()).mean(1).add(1e-8).sqrt()
    vertical = v[..., 1].square().mean(1).add(1e-8).sqrt()
    expenditure = a.square().sum(-1).add(1e-8).sqrt().mean(1)
    jerk = ((d2[:, 1:] - d2[:, :-1]) * fps**3).square().sum(-1).add(1e-8).sqrt().mean(1)
    return torch.stack([horizontal, vertical, expenditure, jerk], dim=-1)


def draw_batch(pairs: dict[int, PairSet], size: int, rng: np.random.Generator) -> PairSet:
    """A batch of one window length (drawn in proportion to the pairs of each length)."""
    lengths = sorted(pairs)
    counts = np.array([len(pairs[f].z) for f in lengths], dtype=np.float64)
    group = pairs[lengths[int(rng.choice(len(lengths), p=counts / counts.sum()))]]
    idx = torch.from_numpy(rng.choice(len(group.z), size=min(size, len(group.z)), replace=False))
    return PairSet(group.z[idx], group.target[idx].float(), group.content[idx], group.style[idx])


def validation_error(prior: Prior, student: torch.nn.Module, val: dict[int, PairSet], cfg: DistillConfig) -> dict:
    """The student's held-out error: feature MSE and mean joint distance (cm) to the targets."""
    feat, joint, n = 0.0, 0.0, 0
    with torch.no_grad():
        for group in val.values():
            pred = chain_call(prior, student, group.z, cfg, group.content, group.style)
            target = group.target.float()
            feat += float((pred - target).square().mean()) * len(pred)
            dist = (prior.to_joints(pred) - prior.to_joints(target)).norm(dim=-1).mean()
            joint += float(dist) * 100 * len(pred)
            n += len(pred)
    return {"val_feat": round(feat / n, 5), "val_joint_cm": round(joint / n, 3)}


def lr_at(step: int, cfg: DistillConfig) -> float:
    """Linear warm-up, then cosine decay to 0.1x over cfg.steps."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    frac = min(1.0, (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup))
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * frac)))


@dataclass
class StudentRun:
    """What a distillation checkpoint holds: the student, its EMA, the optimiser, the step and the log."""

    student: Denoiser
    ema: Denoiser
    opt: torch.optim.Optimizer
    step: int = 0
    elapsed: float = 0.0
    log: list | None = None

    @staticmethod
    def start(teacher: Prior, cfg: DistillConfig, ckpt: Path, init: Path | None = None) -> StudentRun:
        """Resume from ckpt when it exists, else a student and EMA initialised from the student of `init` (any
        file `attach_student` reads), or from the teacher."""
        start = teacher.model if init is None else attach_student(copy.copy(teacher), init).student
        student = copy.deepcopy(start).train().requires_grad_(True)
        ema = copy.deepcopy(start).eval().requires_grad_(False)
        opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        run = StudentRun(student, ema, opt, log=[])
        if ckpt.exists():
            run.resume(torch.load(ckpt, map_location="cpu", weights_only=False))
        return run

    config_key = "distill_config"  # how a checkpoint says what made it (`attach_student` tells them apart by it)

    def resume(self, state: dict) -> None:
        """This run as the checkpoint `state` (a loaded `save`) left it."""
        self.student.load_state_dict(state["student"])
        self.ema.load_state_dict(state["ema"])
        self.opt.load_state_dict(state["opt"])
        self.step, self.elapsed, self.log = state["step"], state["elapsed"], state["log"]

    def save(self, ckpt: Path, cfg, **extra) -> None:
        """The run to ckpt (its config under `config_key`, and `extra` entries), atomically."""
        save_atomic({"student": self.student.state_dict(), "ema": self.ema.state_dict(), "opt": self.opt.state_dict(),
                     "step": self.step, "elapsed": self.elapsed, "log": self.log, self.config_key: asdict(cfg),
                     "model_config": self.ema.cfg.to_dict(), **extra}, ckpt)

    def snapshot(self, path: Path, cfg: DistillConfig) -> None:
        """The EMA student alone, fp16: what `attach_student` reads and `--export` ships."""
        torch.save({**student_state(self.ema, cfg.student_t, refine_t=cfg.refine_t), "step": self.step,
                    "distill_config": asdict(cfg)}, path)


def student_step(run, total: torch.Tensor, lr: float, ema: float) -> None:
    """One optimiser step of run.student (run: anything with student, ema and opt) on the loss total,
    the gradient clipped at 1, then its EMA with decay `ema`."""
    for group in run.opt.param_groups:
        group["lr"] = lr
    run.opt.zero_grad(set_to_none=True)
    total.backward()
    torch.nn.utils.clip_grad_norm_(run.student.parameters(), 1.0)
    run.opt.step()
    with torch.no_grad():
        for pe, pm in zip(run.ema.parameters(), run.student.parameters(), strict=True):
            pe.lerp_(pm, 1 - ema)


def train_student(run_dir: Path, teacher: Prior, cfg: DistillConfig, log, init: Path | None = None,
                  pairs_dir: Path | None = None) -> StudentRun:
    """Phase 2 (resumable): train the student on the cached pairs (of pairs_dir, by default run_dir's) until
    cfg.steps (or stop_at); a new run starts from the student of `init` when given, else the teacher's call."""
    pairs_dir = pairs_dir or run_dir
    train_pairs = load_pairs(pairs_dir, cfg, range(cfg.chunks - cfg.val_chunks))
    val_pairs = load_pairs(pairs_dir, cfg, range(cfg.chunks - cfg.val_chunks, cfg.chunks))
    run_dir.mkdir(parents=True, exist_ok=True)
    run = StudentRun.start(teacher, cfg, run_dir / "last.pt", init)
    if run.step == 0:
        start = "the teacher's own call" if init is None else f"the student of {init}"
        log(f"start: {json.dumps(validation_error(teacher, run.ema, val_pairs, cfg))} ({start})")
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    t0, elapsed0, last_report = time.time(), run.elapsed, time.time()
    while run.step < end:
        rng = np.random.default_rng([cfg.seed, run.step])  # a resumed run draws the same batches
        batch = draw_batch(train_pairs, cfg.batch, rng)
        pred = chain_call(teacher, run.student, batch.z, cfg, batch.content, batch.style)
        terms = distill_losses(teacher, pred, batch.target, cfg)
        student_step(run, terms["total"], lr_at(run.step, cfg), min(cfg.ema, (run.step + 1) / (run.step + 10)))
        run.step += 1
        run.elapsed = elapsed0 + time.time() - t0
        run.log.append({"step": run.step, "frames": batch.z.shape[1],
                        **{k: round(float(v.detach()), 4) for k, v in terms.items()}})
        if run.step % cfg.save_every == 0 or run.step == end:
            pace = (time.time() - last_report) / cfg.save_every
            row = {**run.log[-1], **validation_error(teacher, run.ema, val_pairs, cfg),
                   "s_per_step": round(pace, 2), "elapsed_s": round(run.elapsed)}
            run.log[-1] = row
            run.save(run_dir / "last.pt", cfg)
            log(json.dumps(row))
            last_report = time.time()
        if run.step % cfg.snapshot_every == 0 or run.step == end:
            run.snapshot(run_dir / f"student_{run.step:05d}.pt", cfg)
    return run


# --- the student as part of a prior ----------------------------------------------------------------

def attach_student(prior: Prior, path: Path | str, refine_t: int | None = None) -> Prior:
    """The prior with the student of `path` (a snapshot `student_*.pt`, a run's `last.pt`: its EMA, or
    a prior file that carries one) as `prior.student`, in float32, eval mode. refine_t: the teacher's
    second call of the student's chain (`Prior.student_refine_t`; 0: none; None: the file's own)."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    about = {"step": state.get("step"), "distill_config": state.get("distill_config"),
             **{k: state[k] for k in FINE_TUNE_CONFIGS if k in state}}
    if "progressive_config" in state:  # dno.prior.progressive's stage
        about.update({k: state[k] for k in ("progressive_config", "stage", "train_seconds")})
    if "progressive_config" in state and "ema" in state:
        raise ValueError(f"{path} is a progressive distillation's checkpoint in progress; pass a finished stage "
                         f"(stage_K.pt beside it)")
    if "distill_config" in state and "ema" in state:  # a run's checkpoint
        about["train_seconds"] = round(state["elapsed"], 1)
        state = {"student_config": state["model_config"], "student": state["ema"],
                 "student_t": state["distill_config"]["student_t"],
                 "student_refine_t": state["distill_config"].get("refine_t", 0)}
    elif "student" in state and "student_config" not in state:  # a snapshot written before student_state
        state = {**state, "student_config": state["model_config"]}
    if "student" not in state:
        raise ValueError(f"{path} holds no student; pass a distillation snapshot (student_*.pt), a run's last.pt "
                         f"or a prior file written by `python -m dno.prior.distill --export`")
    previous = prior.student
    prior.student, prior.student_t, prior.student_refine_t, prior.student_steps = student_of(state)
    if prior.student_encoder is not None and (previous is None or fingerprint(previous) != fingerprint(prior.student)):
        prior.student_encoder = None  # it encodes for the student it was trained for
    if refine_t is not None:
        prior.student_refine_t = refine_t
    made_by = {*FINE_TUNE_CONFIGS, "progressive_config"}
    if about["distill_config"] is not None or about.keys() & made_by:  # a training's file: the prior says how
        prior.info = {**(prior.info or {}), "student": about}
    return prior


def add_config_options(ap: argparse.ArgumentParser, config_type: type) -> None:
    """An option --field-name per field of the dataclass config_type: a flag for a bool, ints for a tuple."""
    for f in fields(config_type):
        kind = type(f.default)
        if kind is bool:
            ap.add_argument(f"--{f.name.replace('_', '-')}", action="store_true")
        elif kind is tuple:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=int, nargs="+", default=list(f.default))
        else:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default)


def config_from(args: argparse.Namespace, config_type: type):
    """The config_type of the options `add_config_options` added (lists back to tuples)."""
    return config_type(**{f.name: tuple(v) if isinstance(v := getattr(args, f.name), list) else v
                          for f in fields(config_type)})


def parse_run(ap: argparse.ArgumentParser, config_type: type, argv: list[str] | None):
    """ap's options plus one per field of config_type (`add_config_options`), parsed: (args, the config, a
    `run_logger` of args.run_dir), with torch set to args.threads threads."""
    add_config_options(ap, config_type)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    return args, config_from(args, config_type), run_logger(args.run_dir)


def run_logger(run_dir: Path):
    """A log(line) that prints the line with the time and appends it to run_dir/log.txt (made if missing)."""
    run_dir.mkdir(parents=True, exist_ok=True)

    def log(line: str) -> None:
        stamped = f"{time.strftime('%H:%M:%S')} {line}"
        print(stamped, flush=True)
        with open(run_dir / "log.txt", "a") as f:
            f.write(stamped + "\n")

    return log


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Distil a prior's sampler into a one-call student.")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/student"), help="run folder (resumes)")
    ap.add_argument("--teacher", type=Path, default=None, help="the teacher prior (default assets/prior.pt)")
    ap.add_argument("--phase", choices=("all", "pairs", "train", "export"), default="all",
                    help="export: neither pairs nor training, only --export / --ship")
    ap.add_argument("--export", type=Path, default=None,
                    help="write the teacher prior with the student inside (fp16) here when done")
    ap.add_argument("--student", type=Path, default=None,
                    help="with --export: the student to ship (a snapshot student_*.pt; default: the run's last EMA)")
    ap.add_argument("--init", type=Path, default=None,
                    help="train: start a new run from this student (a snapshot, a run's last.pt or a prior file "
                         "that carries one) instead of the teacher's own call")
    ap.add_argument("--pairs-dir", type=Path, default=None,
                    help="train: the run folder whose cached pairs to use (default: --run-dir's own)")
    ap.add_argument("--ship", type=Path, default=None, metavar="OUT",
                    help="write --student (default: the run's last EMA) alone, fp16, with its chain's second call at "
                         "--ship-refine-t, as the student asset `load_prior()` attaches (assets/student.pt)")
    ap.add_argument("--ship-refine-t", type=int, default=None, metavar="T",
                    help="with --ship: the teacher's second call (0: one call; default: the file's own)")
    ap.add_argument("--pair-shard", type=int, nargs=2, default=(0, 1), metavar=("I", "N"),
                    help="pairs: make only the chunks k with k %% N == I (run N processes, I = 0..N-1, to share it)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (one core: the others are shared)")
    args, cfg, log = parse_run(ap, DistillConfig, argv)
    if args.pairs_dir is not None and args.phase != "train":
        ap.error("--pairs-dir reads another run's pairs: use it with --phase train")
    if not 0 <= args.pair_shard[0] < args.pair_shard[1]:
        ap.error(f"--pair-shard {args.pair_shard[0]} {args.pair_shard[1]}: I must be in 0..N-1")
    if args.pair_shard[1] > 1 and args.phase != "pairs":
        ap.error("--pair-shard makes a share of the pairs: use it with --phase pairs, then train in one process")
    teacher = load_prior(args.teacher)
    log(f"config {json.dumps(asdict(cfg))}")
    if args.phase in ("all", "pairs"):
        make_pairs(args.run_dir, teacher, cfg, log, tuple(args.pair_shard))
    if args.phase in ("all", "train"):
        train_student(args.run_dir, teacher, cfg, log, init=args.init, pairs_dir=args.pairs_dir)
    if args.export:
        attach_student(teacher, args.student or args.run_dir / "last.pt")
        teacher.save(args.export)
        log(f"wrote {args.export}")
    if args.ship:
        ship_student(teacher, args.student or args.run_dir / "last.pt", args.ship, args.ship_refine_t)
        log(f"wrote {args.ship}")


def ship_student(teacher: Prior, source: Path, out: Path, refine_t: int | None = None) -> None:
    """The student of `source` (any file `attach_student` reads) alone to `out`, fp16, its chain's second call
    at refine_t (None: the source's own), with the step and the config that made it."""
    prior = attach_student(copy.copy(teacher), source, refine_t)
    about = (prior.info or {}).get("student", {})
    save_atomic({**student_state(prior.student, prior.student_t, True, prior.student_refine_t, prior.student_steps),
                 **{k: v for k, v in about.items() if v is not None}}, out)


if __name__ == "__main__":
    main()
