"""The one-call student as an editor setting (`Settings.student`), on the tiny prior with a tiny student
attached (the seed-1 tiny model, another map than the chain's, so the tests can tell them apart): the
document decodes and optimises through `Prior.decode(z, student=True)`, projects keep the setting,
a prior without a student refuses it with a clear error, and the Optimizer panel's checkbox follows
whether the prior carries one. Also the import fit through the student (`dno.optim.tasks.fit_latent`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from app import events as ev
from dno.motion.skeleton import JOINT_NAMES
from dno.optim.criteria import JointTarget
from dno.optim.optimize import DNOConfig
from dno.optim.run import DecodeError, Decoding, Problem, Run, decode_motion
from dno.optim.tasks import fit_latent, random_latent
from dno.prior.distill import attach_student
from dno.prior.prior import student_state
from editing import EditConfig, EditError, Session, Settings

FRAMES = 40
WRIST = JOINT_NAMES.index("right_wrist")
EDIT = EditConfig(max_steps=3, tol_cm=0.0, task_steps=3, fit_steps=3, settle_s=0.0)


@pytest.fixture(scope="module")
def student_prior(tmp_path_factory, tiny_prior, tiny_prior_of):
    """A copy of the tiny prior carrying a student: the seed-1 tiny model, attached from a file."""
    path = tmp_path_factory.mktemp("student") / "student.pt"
    torch.save(student_state(tiny_prior_of(1).model, 999, half=False), path)
    return attach_student(replace(tiny_prior), path)


@pytest.fixture
def session_on(one_torch_thread):
    made = []

    def make(prior, **settings) -> Session:
        s = Session(prior, settings=Settings(ddim_steps=2, edit=EDIT, **settings), threads=1, autosave=False)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def latent(seed: int = 3) -> np.ndarray:
    return random_latent(1, FRAMES, seed)[0].numpy()


def test_a_student_decoding_is_the_students_one_call(student_prior):
    z = latent()
    shown = decode_motion(student_prior, z, Decoding(student=True)).joints
    with torch.no_grad():
        expected = student_prior.to_joints(student_prior.decode(torch.from_numpy(z)[None], student=True))[0].numpy()
    np.testing.assert_array_equal(shown, expected)
    chain = decode_motion(student_prior, z, Decoding(ddim_steps=2)).joints
    assert np.abs(shown - chain).mean() > 1e-3  # the student is another map than the 2-step chain


def test_a_run_optimises_through_the_student(student_prior):
    z0 = latent()
    start = decode_motion(student_prior, z0, Decoding(student=True)).joints
    target = JointTarget.at(FRAMES, [(20, WRIST, tuple(start[20, WRIST] + np.array([0.1, 0.0, 0.0])))])
    problem = Problem(target, target, 0.0, 5, DNOConfig(steps=10, warmup=1, ddim_steps=2))
    run = Run(student_prior, Decoding(student=True), z0, problem)
    assert run.dno.timesteps == [student_prior.student_t]
    for _ in range(3):
        run.step()
    shown = decode_motion(student_prior, run.shown_z, Decoding(student=True)).joints
    np.testing.assert_allclose(run.preview.joints, shown, atol=1e-5)


def test_a_student_decoding_without_a_student_is_a_clear_error(tiny_prior):
    with pytest.raises(DecodeError, match="one-call student.*prior has none"):
        decode_motion(tiny_prior, latent(), Decoding(student=True))


def test_the_session_generates_edits_and_saves_through_the_student(student_prior, tiny_prior, session_on, tmp_path):
    s = session_on(student_prior)
    assert s.rig.student and not s.settings.student  # off by default
    s.configure(student=True)
    s.generate(seed=1, frames=FRAMES)
    s.wait()
    entry = s.history.current
    assert entry.settings.student
    with torch.no_grad():
        expected = student_prior.to_joints(student_prior.decode(torch.tensor(entry.z)[None], student=True))
    np.testing.assert_allclose(s.motion.joints, expected[0].numpy(), atol=1e-6)
    s.drag("right_wrist", 20, tuple(s.motion.joints[20, WRIST] + np.array([0.1, 0.0, 0.0])))
    s.wait()
    edited = s.history.current
    assert edited.settings.student and not np.array_equal(edited.z, entry.z)
    s.save(tmp_path / "student.dno")
    s.wait()
    again = session_on(student_prior)
    again.open_project(tmp_path / "student.dno")
    again.wait()
    assert again.history.current.settings.student
    np.testing.assert_array_equal(again.motion.joints, s.motion.joints)
    plain = session_on(tiny_prior)  # the same teacher weights, no student: the latents cannot be shown
    plain.open_project(tmp_path / "student.dno")
    with pytest.raises(EditError, match="one-call student"):
        plain.wait()


def test_an_import_fits_through_the_student(student_prior, session_on, synth_walk):
    s = session_on(student_prior, student=True)
    s.import_motion(synth_walk[:FRAMES], label="walk")
    s.wait()
    entry = s.history.current
    assert entry.settings.student and entry.info.get("steps", 0) > 0
    shown = s.motion.joints  # the fit through the student plus the detail offsets: the clip itself
    plain = decode_motion(student_prior, entry.z, Decoding(student=True)).joints
    np.testing.assert_allclose(plain + entry.settings.detail.offsets, shown, atol=1e-5)


def test_configure_refuses_the_student_when_the_prior_has_none(tiny_prior, session_on):
    s = session_on(tiny_prior)
    assert not s.rig.student
    with pytest.raises(EditError, match="no one-call student.*distill --export"):
        s.configure(student=True)
    assert not s.settings.student
    s.configure(student=False)  # turning it off is always allowed


def test_a_fit_through_the_student_starts_from_the_teachers_inversion(student_prior, synth_walk, one_torch_thread):
    clip = synth_walk[None, :FRAMES]
    fit = fit_latent(student_prior, clip, steps=6, warmup=1, student=True)
    with torch.no_grad():
        decoded = student_prior.to_joints(student_prior.decode(fit.z, student=True)).numpy()
    np.testing.assert_allclose(fit.joints, decoded, atol=1e-5)  # the fitted latent means its motion under the student
    assert fit.fit_cm[0] < fit.inversion_cm[0]


def optimizer_studio(headless_gl, project_paths, session):
    from app.headless import HeadlessStudio
    from app.host import DefaultMotion, Host

    host = Host.ready(session, default=DefaultMotion(seed=1, frames=FRAMES, content=None))
    studio = HeadlessStudio(host, (1100, 1000), ctx=headless_gl)
    studio.settle()
    return studio


@pytest.mark.parametrize("has_student", [True, False])
def test_the_optimizer_panel_checkbox_follows_the_prior(has_student, student_prior, tiny_prior, session_on,
                                                        headless_gl, project_paths):
    s = session_on(student_prior if has_student else tiny_prior)
    hs = optimizer_studio(headless_gl, project_paths, s)
    try:
        x0, y0, x1, y1 = hs.state.rects["student checkbox"]
        px0, py0, px1, py1 = hs.state.rects["panel Optimizer"]
        assert px0 <= x0 and y1 <= py1  # drawn inside the panel, where a click reaches it
        hs.play(ev.click(x0 + 8, (y0 + y1) / 2))
        assert s.settings.student == has_student  # a disabled checkbox does nothing
    finally:
        hs.release()
