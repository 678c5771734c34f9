"""bench.locomotion on the shipped prior and the cached validation walks (skipped where the cache is missing)."""

import json

import pytest

from bench import locomotion
from dno.prior.data import CACHE

pytestmark = pytest.mark.skipif(not CACHE.exists(), reason="no prior data cache (python -m dno.prior.data --build)")


def test_real_walks_plant_a_foot_and_samples_are_scored(tmp_path):
    out = tmp_path / "loco.json"
    locomotion.main(["assets/prior.pt", "--n", "2", "--seeds", "1", "--steps", "2", "--frames", "40",
                     "--contents", "walk", "--json", str(out)])
    result = json.loads(out.read_text())
    real = result["real"]
    assert real["windows"] > 100
    assert real["locomotion"] > 0.4  # validation walks travel most of the time ...
    assert real["planted_toe_speed"] < 0.15  # ... on a planted foot
    row = result["assets/prior.pt"]
    assert 0.0 <= row["locomotion"] <= 1.0 and row["jitter"] > 0
    assert len(row["per_seed"]) == 1


def test_unknown_content_says_what_to_choose():
    with pytest.raises(ValueError, match="choose from"):
        locomotion.real_figures(["moonwalk"], 40)
