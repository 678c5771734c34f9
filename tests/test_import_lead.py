"""The import fit's lead phase: `FeatureTarget`, `Problem.lead` in `dno.optim.run.Run`, and
`editing.problems.import_problem`, which opens an import's fit with the take's features."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dno.optim.criteria import Criterion, FeatureTarget
from dno.optim.run import Decoding, Run
from dno.optim.tasks import features_of
from editing import EditConfig, Settings
from editing.problems import FIT_DECORR, fit_start, import_problem
from tests import synth


def test_a_feature_target_is_zero_at_its_target_checks_its_shape_and_round_trips():
    target = np.random.default_rng(0).normal(size=(2, 5, 263)).astype(np.float32)
    c = FeatureTarget(target, weight=2.0)
    x = torch.tensor(target)
    assert torch.equal(c.loss(None, x), torch.zeros(2))
    moved = x.clone()
    moved[1, 3, 7] += 1.0  # one of 5 x 263 values off by 1: mean square 1 / 1315, times the weight
    np.testing.assert_allclose(c.loss(None, moved).numpy(), [0.0, 2.0 / (5 * 263)], rtol=1e-5)
    back = Criterion.from_json(c.to_json())
    assert torch.equal(back.loss(None, moved), c.loss(None, moved))
    with pytest.raises(ValueError, match="features"):
        FeatureTarget(np.zeros((5, 22, 3), np.float32))


def test_a_lead_phase_takes_its_steps_then_the_criterion_from_the_closest_latent_it_showed(tiny_prior):
    clip = synth.on_skeleton(24, tiny_prior.offsets, seed=1).astype(np.float32)
    settings = Settings(edit=EditConfig(fit_steps=9, fit_lead_steps=3, fit_tol_cm=0.0))
    problem = import_problem(tiny_prior, settings, clip)
    assert problem.lead_steps == 3 and isinstance(problem.lead, FeatureTarget)
    np.testing.assert_array_equal(problem.lead.target, features_of(tiny_prior, clip[None]).numpy())
    run = Run(tiny_prior, Decoding(ddim_steps=2), fit_start(tiny_prior, clip, settings), problem)
    assert run.dno.criterion is problem.lead and run.dno.cfg.steps == 3
    shown = []
    for _ in range(3):
        run.step()
        shown.append((run.objective, run.shown_z.copy()))
    best = min(shown, key=lambda s: s[0])[1]
    assert not run.leading and run.dno.criterion is problem.criterion and run.dno.cfg.steps == 6
    np.testing.assert_array_equal(run.dno.z[0].numpy(), best)  # the joint fit goes on from the closest
    while not run.reason:
        run.step()
    assert run.steps == 9 and run.reason == "steps"  # the lead's steps count in the budget


def test_the_lead_is_at_most_a_third_of_the_fit_and_off_at_zero(tiny_prior):
    clip = synth.on_skeleton(24, tiny_prior.offsets).astype(np.float32)
    assert import_problem(tiny_prior, Settings(edit=EditConfig(fit_steps=6)), clip).lead_steps == 2
    off = import_problem(tiny_prior, Settings(edit=EditConfig(fit_lead_steps=0)), clip)
    assert off.lead is None and off.lead_steps == 0
    run = Run(tiny_prior, Decoding(ddim_steps=2), fit_start(tiny_prior, clip, Settings()), off)
    assert not run.leading and run.dno.criterion is off.criterion


def test_an_import_fits_without_the_decorrelation_term_through_either_chain(tiny_prior):
    clip = synth.on_skeleton(24, tiny_prior.offsets).astype(np.float32)
    chain = import_problem(tiny_prior, Settings(), clip).cfg
    student = import_problem(tiny_prior, Settings(student=True), clip).cfg
    assert chain.lambda_decorr == student.lambda_decorr == FIT_DECORR == 0.0
    assert (chain.lr, chain.steps) == (student.lr, student.steps)
