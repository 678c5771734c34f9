"""Exact values of dno.evaluation.metrics on synthetic motions."""

from __future__ import annotations

import numpy as np
import pytest

from dno.evaluation import metrics
from dno.motion.skeleton import FPS, MIRROR_PERM, NUM_JOINTS, REST_DIRECTIONS, fk

# Plausible bone lengths (m) for the rest directions of dno.motion.skeleton; index = joint.
_LENGTHS = np.array([0, .1, .1, .12, .4, .4, .14, .4, .4, .06, .12, .12, .2, .08, .08, .12, .12, .12,
                     .27, .27, .25, .25])


def standing_pose() -> np.ndarray:
    """A T-pose (22, 3) facing +Z with the ankles and toes on the floor (y = 0)."""
    offsets = REST_DIRECTIONS * _LENGTHS[:, None]
    pose = fk(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.zeros(3), offsets)
    return pose - np.array([0.0, pose[:, 1].min(), 0.0])


def moving(velocity, frames: int = 40) -> np.ndarray:
    """The standing pose translated at a constant velocity (3,) m/s → (frames, 22, 3)."""
    t = np.arange(frames)[:, None, None] / FPS
    return standing_pose()[None] + t * np.asarray(velocity, dtype=np.float64)


def wobbly(seed: int = 0, n: int = 4, frames: int = 60) -> np.ndarray:
    """Smoothly perturbed, drifting poses (n, frames, 22, 3) that trigger many relations."""
    rng = np.random.default_rng(seed)
    noise = np.cumsum(rng.normal(0, 0.03, (n, frames, NUM_JOINTS, 3)), axis=1)
    drift = np.cumsum(rng.normal(0, 0.02, (n, frames, 1, 3)), axis=1)
    return standing_pose() + noise + drift


def test_sliding_foot_skates_on_every_frame():
    x = moving([1.0, 0.0, 0.0])
    assert metrics.foot_skating_frames(x).all()
    assert metrics.foot_skating_ratio(x) == 1.0


def test_skating_is_flagged_exactly_on_the_sliding_frames():
    pose = standing_pose()
    x = np.repeat(pose[None], 40, axis=0)
    offset = np.clip(np.arange(40) - 10, 0, 20) / FPS  # 1 m/s over transitions 10..29, still elsewhere
    x[:, :, 2] += offset[:, None]
    flags = metrics.foot_skating_frames(x)[0]
    np.testing.assert_array_equal(np.flatnonzero(flags), np.arange(10, 30))
    assert metrics.foot_skating_ratio(x) == pytest.approx(20 / 39)


def test_no_skating_when_lifted_slow_or_still():
    assert metrics.foot_skating_ratio(moving([1.0, 0.0, 0.0]) + [0.0, 0.1, 0.0]) == 0.0
    assert metrics.foot_skating_ratio(moving([0.4, 0.0, 0.0])) == 0.0
    assert metrics.foot_skating_ratio(moving([0.0, 0.0, 0.0])) == 0.0


def test_locomotion_figures_tell_a_planted_foot_from_a_glide():
    pose = standing_pose()
    still = np.repeat(pose[None], 40, axis=0)
    assert metrics.locomotion_figures(still)["locomotion"] == 0.0
    assert np.isnan(metrics.locomotion_figures(still)["planted_toe_speed"])
    glide = moving([1.5, 0.0, 0.0])  # the whole body slides at 1.5 m/s, feet on the floor
    figures = metrics.locomotion_figures(glide)
    assert figures["locomotion"] == 1.0 and figures["locomotion_skating"] == 1.0
    assert figures["planted_toe_speed"] == pytest.approx(1.5)
    step = glide.copy()  # the same travel with the left toe planted for the first 20 frames
    step[:20, 10] = step[0, 10]
    figures = metrics.locomotion_figures(step)
    assert figures["locomotion"] == 1.0
    assert figures["planted_toe_speed"] == pytest.approx(1.5 * (len(step) - 20) / (len(step) - 1))


def test_static_pose_has_no_jitter():
    assert metrics.jitter(moving([0.0, 0.0, 0.0])) == 0.0
    assert metrics.jitter(moving([1.0, 0.0, 2.0])) == pytest.approx(0.0, abs=1e-9)


def test_cubic_trajectory_has_exact_jitter():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(NUM_JOINTS, 3))  # m/s³ coefficient of t³ per joint and axis
    b, c = rng.normal(size=(2, NUM_JOINTS, 3))
    t = (np.arange(30) / FPS)[:, None, None]
    x = standing_pose() + a * t**3 + b * t**2 + c * t
    expected = np.linalg.norm(6 * a, axis=-1).mean()
    assert metrics.jitter(x) == pytest.approx(expected, rel=1e-6)


def test_mpjpe_exact_and_masked():
    x = wobbly(n=2)
    shifted = x + np.array([0.03, 0.04, 0.0])
    assert metrics.mpjpe_cm(shifted, x) == pytest.approx(5.0)
    y = x.copy()
    y[:, :, 0] += [0.0, 0.1, 0.0]  # only the pelvis is 10 cm off
    mask = np.zeros((x.shape[1], NUM_JOINTS), bool)
    mask[:, [0, 10]] = True
    assert metrics.mpjpe_cm(y, x, mask) == pytest.approx(5.0)
    assert metrics.mpjpe_cm(y, x) == pytest.approx(10.0 / NUM_JOINTS)
    with pytest.raises(ValueError, match="mask selects no joint"):
        metrics.mpjpe_cm(y, x, np.zeros_like(mask))


def test_bone_length_error_and_std():
    x = moving([0.5, 0.0, 0.3])
    assert metrics.bone_length_std_cm(x) == pytest.approx(0.0, abs=1e-9)
    assert metrics.bone_length_error_cm(x, _LENGTHS[1:]) == pytest.approx(0.0, abs=1e-9)
    root = x[:, :1]
    scale = np.where(np.arange(len(x)) % 2 == 0, 1.05, 0.95)[:, None, None]
    y = root + (x - root) * scale  # every bone alternates between 1.05 and 0.95 of its length
    assert metrics.bone_length_std_cm(y) == pytest.approx(5.0 * _LENGTHS[1:].mean())
    assert metrics.bone_length_error_cm(y, x) == pytest.approx(5.0 * _LENGTHS[1:].mean())


def test_kinetic_features_of_uniform_motion():
    feats = metrics.kinetic_features(moving([1.0, 0.5, 0.0]))
    assert feats.shape == (1, 3 * NUM_JOINTS)
    np.testing.assert_allclose(feats.reshape(NUM_JOINTS, 3), np.tile([0.5, 0.125, 0.0], (NUM_JOINTS, 1)),
                               atol=1e-9)


def test_frechet_closed_form():
    mu1, mu2 = np.array([0.0, 1.0, 2.0]), np.array([1.0, -1.0, 2.0])
    v1, v2 = np.array([1.0, 4.0, 9.0]), np.array([4.0, 1.0, 9.0])
    expected = 1 + 4 + (1 - 2) ** 2 + (2 - 1) ** 2
    got = metrics.frechet_from_stats(mu1, np.diag(v1), mu2, np.diag(v2), eps=0.0)
    assert got == pytest.approx(expected, rel=1e-9)


def test_fid_of_a_set_with_itself_is_zero():
    feats = np.random.default_rng(2).normal(size=(300, 8)) * [1, 2, 3, 4, 5, 6, 7, 8]
    assert metrics.fid(feats, feats) == pytest.approx(0.0, abs=1e-6)
    x = wobbly(n=40)
    assert metrics.fid_k(x, x) == pytest.approx(0.0, abs=1e-5)
    assert metrics.fid_g(x, x) == pytest.approx(0.0, abs=1e-5)


def test_fid_of_shifted_gaussians_matches_the_closed_form():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(20000, 4))
    b = rng.normal(size=(20000, 4)) + [1.0, 0.0, 0.0, 0.0]
    assert metrics.frechet_distance(a, b) == pytest.approx(1.0, abs=0.05)
    c = rng.normal(size=(20000, 4)) * [2.0, 1.0, 1.0, 1.0]  # std 2 in one dim: (2 - 1)² = 1
    assert metrics.frechet_distance(a, c) == pytest.approx(1.0, abs=0.05)


def test_fid_survives_rank_deficient_features():
    feats = np.random.default_rng(4).normal(size=(10, 30))  # fewer samples than dimensions
    feats[:, 5] = 1.0  # and a constant dimension
    value = metrics.fid(feats + 0.1, feats)
    assert np.isfinite(value) and value >= 0.0


def test_geometric_features_swap_sides_under_mirroring():
    x = wobbly(seed=5)
    mirrored = x[:, :, list(MIRROR_PERM)] * np.array([-1.0, 1.0, 1.0])
    f, g = metrics.geometric_features(x), metrics.geometric_features(mirrored)
    names = list(metrics.GEOMETRIC_NAMES)
    swap = [names.index(n.replace("left", "@").replace("right", "left").replace("@", "right")) for n in names]
    assert f.shape == (4, len(names)) and 30 <= len(names) <= 40
    assert ((f >= 0) & (f <= 1)).all() and 0 < f.mean() < 1
    np.testing.assert_allclose(g, f[:, swap], atol=1.5 / x.shape[1])


def test_geometric_features_of_a_static_and_a_raised_hand_pose():
    x = moving([0.0, 0.0, 0.0])
    names = metrics.GEOMETRIC_NAMES
    f = dict(zip(names, metrics.geometric_features(x)[0], strict=True))
    assert all(f[n] == 0.0 for n in names if "fast" in n or "move" in n)
    assert f["left hand above neck"] == 0.0 and f["left upper arm raised"] == 1.0
    x[:, 20] = x[:, 16] + [0.0, 0.5, 0.0]  # left wrist straight above the shoulder
    f = dict(zip(names, metrics.geometric_features(x)[0], strict=True))
    assert f["left hand above neck"] == 1.0 and f["right hand above neck"] == 0.0


def test_nn_distance_ignores_heading_and_position():
    x = wobbly(seed=6, n=3)
    yaw = 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    moved = x @ rot.T + np.array([2.0, 0.0, -1.0])
    reference = np.concatenate([wobbly(seed=7, n=5), moved[::-1]])
    np.testing.assert_allclose(metrics.nn_distance(x, reference), 0.0, atol=1e-5)
    lifted = np.concatenate([wobbly(seed=7, n=5), x + [0.0, 0.1, 0.0]])
    np.testing.assert_allclose(metrics.nn_distance(x, lifted, candidates=2), 0.1, atol=1e-5)


def test_shape_errors_say_what_to_pass():
    with pytest.raises(ValueError, match=r"\(N, F, 22, 3\)"):
        metrics.jitter(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="same shape"):
        metrics.mpjpe_cm(np.zeros((5, 22, 3)), np.zeros((6, 22, 3)))


def test_bench_prior_plumbing_on_synthetic_windows():
    from bench import prior as bench

    real = bench.RealSet(wobbly(seed=8, n=40, frames=40), wobbly(seed=9, n=20, frames=40),
                         wobbly(seed=10, n=20, frames=40))
    result = bench.evaluate(real, lambda n, seed: wobbly(seed=100 + seed, n=n, frames=40), n=16, seeds=2)
    for row in ("samples", "real", "samples_std"):
        assert set(result[row]) == set(bench.KEYS)
        assert all(np.isfinite(v) for v in result[row].values())
    assert set(result["floor"]) == {"fid_k", "fid_g"} and len(result["samples_per_seed"]) == 2
    assert result["counts"]["nn_reference"] == 80
    both = bench.evaluate(real, lambda n, seed: {"samples": wobbly(seed=100 + seed, n=n, frames=40),
                                                 "samples_chain": real.train[:n]}, n=16, seeds=2)
    assert both["samples"] == result["samples"] and both["samples_per_seed"] == result["samples_per_seed"]
    assert len(both["samples_chain_per_seed"]) == 2 and set(both["samples_chain_std"]) == set(bench.KEYS)
    assert both["samples_chain"]["nn_dist"] == pytest.approx(0.0, abs=1e-5)
    copies = bench.evaluate(real, lambda n, seed: real.train[:n], n=16, seeds=1)
    assert copies["samples"]["nn_dist"] == pytest.approx(0.0, abs=1e-5)
    assert copies["real"]["nn_dist"] > 0.01


def test_bench_prior_times_a_model():
    import torch

    from bench import prior as bench

    class Tiny(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.lin = torch.nn.Linear(263, 263)

        def forward(self, x, t):
            return self.lin(x)

    assert np.isfinite(bench.time_fwd_bwd(Tiny(), frames=8, warmup=1, iters=3))
