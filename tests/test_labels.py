"""A fine-tune on takes with a new label: the labelled model grows the label, which starts as the dropped-label
token (so the grown model denoises as before), and the init's labels must be the cache's first ones."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dno.prior.data import Takes
from dno.prior.model import Denoiser, with_labels
from dno.prior.prior import Prior
from dno.prior.train import TINY, labels_of


def _labelled_prior() -> Prior:
    torch.manual_seed(0)
    model = Denoiser(replace(TINY, num_content=2, num_style=1)).eval().requires_grad_(False)
    return Prior(model, torch.zeros(263), torch.ones(263), np.zeros((22, 3)), ["walk", "run"], ["normal"])


def _takes(contents: list[str], styles: list[str]) -> Takes:
    return Takes([np.zeros((40, 263), np.float32)], np.zeros((22, 3)), np.ones(1, int), np.ones(1, int), ["a"],
                 contents, styles)


def test_a_new_label_starts_as_the_dropped_label_and_the_old_ones_stay():
    model = _labelled_prior().model
    grown = with_labels(model, 3, 1)
    assert grown.cfg.num_content == 3 and grown.content.num_embeddings == 4 and grown.style.num_embeddings == 2
    x, t = torch.randn(2, 24, 263), torch.tensor([100, 900])
    with torch.no_grad():
        torch.testing.assert_close(grown(x, t), model(x, t))
        torch.testing.assert_close(grown(x, t, torch.tensor([3, 3]), torch.tensor([0, 0])), model(x, t))
        labels = torch.tensor([1, 2]), torch.tensor([1, 1])
        torch.testing.assert_close(grown(x, t, *labels), model(x, t, *labels))
        # the new label is a weight of its own: changing it moves only its samples
        grown.content.weight[3] += 1.0
        assert not torch.allclose(grown(x, t, torch.tensor([3, 3]), torch.tensor([0, 0])), model(x, t))
        torch.testing.assert_close(grown(x, t, *labels), model(x, t, *labels))
    with pytest.raises(ValueError, match="unconditional"):
        with_labels(Denoiser(TINY), 3, 1)


def test_an_init_takes_the_caches_new_labels_only_when_they_extend_its_own():
    init = _labelled_prior()
    assert labels_of(init, _takes(["walk", "run"], ["normal"])) is init
    grown = labels_of(init, _takes(["walk", "run", "other-studio"], ["normal"]))
    assert grown.content_names == ["walk", "run", "other-studio"] and grown.model.cfg.num_content == 3
    with pytest.raises(ValueError, match="do not extend"):
        labels_of(init, _takes(["run", "walk", "other-studio"], ["normal"]))


def test_a_studio_label_starts_at_zero_its_default_is_the_unlabelled_call_and_it_survives_a_save(tmp_path):
    from dno.prior.model import with_studios
    from dno.prior.prior import load_prior
    from dno.prior.train import TrainConfig, losses

    prior = _labelled_prior()
    grown = with_studios(prior.model)
    assert (grown.cfg.num_studio, grown.cfg.default_studio) == (2, 1) and with_studios(grown) is grown
    x, t = torch.randn(2, 24, 263), torch.tensor([100, 900])
    with torch.no_grad():
        for studio in (None, torch.tensor([1, 1]), torch.tensor([2, 0])):
            torch.testing.assert_close(grown(x, t, studio=studio), prior.model(x, t))  # zeros: as before
        grown.studio.weight[1] += 1.0  # taught: Bandai's studio is what a call without one gets
        torch.testing.assert_close(grown(x, t), grown(x, t, studio=torch.tensor([1, 1])))
        assert not torch.allclose(grown(x, t), grown(x, t, studio=torch.tensor([0, 0])))
    path = tmp_path / "p.pt"
    replace(prior, model=grown).save(path, half=False)
    back = load_prior(path)
    assert back.model.cfg.num_studio == 2 and back.model.cfg.default_studio == 1
    with torch.no_grad():
        torch.testing.assert_close(back.model(x, t), grown(x, t))
    # training passes each window's studio, dropped on its own at studio_drop
    seen = []
    real = grown.forward
    grown.forward = lambda *a: (seen.append(a[4] if len(a) > 4 else None), real(*a))[1]
    none = torch.zeros(2, dtype=torch.long)
    for drop, want in ((0.0, [1, 2]), (1.0, [0, 0])):
        grown.cfg = replace(grown.cfg, studio_drop=drop)
        losses(grown, prior, x, none, none, TrainConfig(), torch.Generator().manual_seed(0), torch.tensor([1, 2]))
        assert seen[-1].tolist() == want


def test_takes_know_their_studio_from_their_names():
    takes = replace(_takes(["walk"], ["normal"]), names=["dataset-1_walk_happy_001.bvh.gz"])
    other = replace(takes, names=["002_01.bvh.gz"])
    assert takes.studio.tolist() == [1] and other.studio.tolist() == [2]


def test_the_label_embeddings_train_at_their_own_lr_scale():
    from dno.prior.model import with_studios
    from dno.prior.train import param_groups

    model = with_studios(_labelled_prior().model)
    (one,) = param_groups(model, 1.0)  # as runs before the option: one group (they resume)
    assert len(one["params"]) == len(list(model.parameters()))
    rest, embed = param_groups(model, 100.0)
    assert embed["lr_scale"] == 100.0 and rest["lr_scale"] == 1.0
    assert {id(p) for p in embed["params"]} == {id(model.content.weight), id(model.style.weight),
                                                 id(model.studio.weight)}
    assert len(rest["params"]) + 3 == len(list(model.parameters()))


def test_a_spread_studio_starts_apart_and_leaves_bandais_calls_as_they_were():
    from dno.prior.model import with_studios

    prior = _labelled_prior()
    grown = with_studios(prior.model, spread=20.0)
    rows = grown.studio.weight.detach()
    assert float(rows[0].abs().max()) == 0.0 and float(rows[1].abs().max()) == 0.0
    assert float(rows[2].norm()) == pytest.approx(20.0, rel=1e-5)
    x, t = torch.randn(2, 24, 263), torch.tensor([100, 900])
    with torch.no_grad():
        torch.testing.assert_close(grown(x, t), prior.model(x, t))  # the default studio: as before
        assert not torch.allclose(grown(x, t, studio=torch.tensor([2, 2])), prior.model(x, t))
