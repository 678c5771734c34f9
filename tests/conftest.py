"""Fixtures the tests share: the tiny prior, sessions on it, synthetic motions and temporary project paths.

The tiny prior is a Denoiser of `dno.prior.train.TINY`'s size with seeded random weights and the
feature statistics of synthetic motions: no trained weights needed, fast on CPU. It is built once
per seed for the whole test run; tests must not change its attributes (train a prior of their own
for that, as tests/test_train.py does).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import settings

from dno.motion.representation import joints_to_features
from dno.prior.model import Denoiser
from dno.prior.prior import Prior, feature_stats
from dno.prior.train import TINY as TINY_TRAIN
from tests import synth

# No timed assertions in tests: a property test's example may take seconds on a loaded machine.
settings.register_profile("dno", deadline=None)
settings.load_profile("dno")

TINY = replace(TINY_TRAIN, max_frames=64)  # dno.prior.train's smoke-test size, windows up to 64 frames
MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"  # the shared takes (bandai, cmu, hdm05)


@functools.cache
def _tiny_prior(seed: int) -> Prior:
    """A Denoiser(TINY) with seeded random weights and feature statistics of synthetic motions."""
    torch.manual_seed(seed)
    model = Denoiser(TINY).eval().requires_grad_(False)
    feats = [joints_to_features(synth.motion(60, s), synth.offsets()) for s in range(3)]
    mean, std = feature_stats(feats)
    return Prior(model, torch.as_tensor(mean), torch.as_tensor(std), synth.offsets(), [], [], ddim_steps=2)


@pytest.fixture(scope="session")
def tiny_prior_of() -> Callable[[int], Prior]:
    """`tiny_prior_of(seed)`: the tiny prior with that seed's weights, built once per seed."""
    return _tiny_prior


@pytest.fixture(scope="session")
def tiny_prior() -> Prior:
    """The tiny prior of seed 0 (2 DDIM steps)."""
    return _tiny_prior(0)


@pytest.fixture(scope="session")
def tiny_prior_file(tmp_path_factory, tiny_prior) -> Path:
    """The seed-0 tiny prior saved in float32 (`Prior.save(half=False)`), for subprocesses and --prior."""
    path = tmp_path_factory.mktemp("prior") / "tiny.pt"
    tiny_prior.save(path, half=False)
    return path


class TinySessions:
    """Makes sessions on the tiny prior: 2 DDIM steps, `RUN_STEPS`-step runs with tolerance 0 (every
    run takes all its steps, a drag too), one torch thread, no autosave unless asked. Closes them at teardown."""

    RUN_STEPS = 3  # the run length per target of every edit, task and import fit

    def __init__(self, prior: Prior) -> None:
        self.prior = prior
        self._made: list = []

    def __call__(self, gate=None, **kw):
        from editing import EditConfig, Session, Settings

        steps = self.RUN_STEPS
        edit = EditConfig(max_steps=steps, tol_cm=0.0, task_steps=steps, task_warp_steps=steps, task_tol_cm=0.0,
                          task_warp_s=0.0, fit_steps=steps, settle_s=0.0)
        kw.setdefault("autosave", False)
        session = Session(self.prior, settings=Settings(ddim_steps=2, edit=edit), threads=1, gate=gate, **kw)
        self._made.append(session)
        return session

    @staticmethod
    def allow(session, n: int) -> None:
        """Let a gated session's worker do `n` units of work (a command or a DNO step) and wait for it."""
        session.gate.allow(n, session._worker.idle)

    def close_all(self) -> None:
        for session in self._made:
            session.close()
        self._made.clear()


@pytest.fixture
def tiny_session(tiny_prior) -> Iterator[TinySessions]:
    """`tiny_session(gate=None, **session_kwargs)`: a new session on the tiny prior (see TinySessions)."""
    sessions = TinySessions(tiny_prior)
    yield sessions
    sessions.close_all()


@pytest.fixture(scope="session")
def synth_offsets() -> np.ndarray:
    """The synthetic skeleton's offsets (22, 3) in metres (tests/synth.py)."""
    return synth.offsets()


@pytest.fixture(scope="session")
def synth_walk() -> np.ndarray:
    """Joints (60, 22, 3) float32 of a synthetic motion travelling forward at 1 m/s, feet on the floor."""
    return synth.motion(60, seed=0).astype(np.float32)


@pytest.fixture(scope="session")
def still_pose() -> np.ndarray:
    """Joints (40, 22, 3) float32: one pose held still, feet on the floor."""
    return synth.still(40)


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """torch on one thread for the test, restored after: on tiny tensors a second thread only contends (a
    100-step tiny-model chain: 0.8 s on one thread, 28 s on two while the 2-core machine is loaded)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@dataclass(frozen=True)
class ProjectPaths:
    """Where a test's project, autosave folder and editor config live (all under its tmp_path)."""

    project: Path
    autosave: Path
    config: Path


@pytest.fixture
def project_paths(tmp_path, monkeypatch) -> ProjectPaths:
    """Temporary project paths; $DNO_STUDIO_AUTOSAVE and $DNO_STUDIO_CONFIG point into them, so nothing the
    test does reaches the user's autosave or recent files."""
    paths = ProjectPaths(tmp_path / "take.dno", tmp_path / "autosave", tmp_path / "config")
    monkeypatch.setenv("DNO_STUDIO_AUTOSAVE", str(paths.autosave))
    monkeypatch.setenv("DNO_STUDIO_CONFIG", str(paths.config))
    return paths


@pytest.fixture(scope="module")
def headless_gl():
    """A headless OpenGL context for the module's editor UI tests (skips them without EGL)."""
    from render import HeadlessUnavailable, create_headless_context

    try:
        ctx = create_headless_context()
    except HeadlessUnavailable as e:
        pytest.skip(f"no headless OpenGL: {e}")
    yield ctx
    ctx.release()


@pytest.fixture
def studio_of(headless_gl, project_paths, tiny_session):
    """`studio_of(size=(1100, 640), frames=40)`: the whole editor UI headless (app.headless.HeadlessStudio)
    on a new tiny session showing the seed-1 default motion of `frames` frames, settled. Released at
    teardown; recent files and the editor's config go to project_paths."""
    from app.headless import HeadlessStudio
    from app.host import DefaultMotion, Host

    made = []

    def make(size: tuple[int, int] = (1100, 640), frames: int = 40):
        session = tiny_session()
        host = Host.ready(session, default=DefaultMotion(seed=1, frames=frames, content=None))
        studio = HeadlessStudio(host, size, ctx=headless_gl)
        made.append(studio)
        studio.settle()
        return studio

    yield make
    for studio in made:
        studio.release()


@pytest.fixture(scope="session")
def bandai_take() -> Path:
    """The first Bandai walk take of the shared mocap folder (30 fps, longer than the tiny prior's window)."""
    files = sorted((MOCAP / "bandai").glob("*walk*.bvh.gz"))
    if not files:
        pytest.skip(f"no Bandai takes in {MOCAP / 'bandai'}")
    return files[0]
