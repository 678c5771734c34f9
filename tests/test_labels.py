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
