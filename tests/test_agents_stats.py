"""slip_envs.agents.stats: the stratified bootstrap, paired differences and the survival AUC,
on synthetic data with known answers (coverage of a known mean, the normal-theory width,
cancellation of a shared episode effect, trapezoid areas by hand)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.agents import stats as S


def _hierarchical(rng, S_, E, mu=1.0, tau=0.3, sigma=0.5):
    """mu + seed effect N(0, tau^2) + episode noise N(0, sigma^2), shape (S, E)."""
    return mu + rng.normal(0, tau, size=(S_, 1)) + rng.normal(0, sigma, size=(S_, E))


def test_two_stage_interval_covers_a_known_mean():
    rng = np.random.default_rng(1)
    trials, hits = 200, 0
    for k in range(trials):
        ci = S.stratified_bootstrap(_hierarchical(rng, 10, 20), n_resamples=1000, seed=k)
        hits += ci[0] <= 1.0 <= ci[1]
    # nominal 95 %; the percentile bootstrap with 10 seeds under-covers slightly, and
    # resampling episodes within seeds widens it a little: between the two
    assert 0.86 <= hits / trials <= 0.995, hits / trials


def test_interval_over_episodes_matches_normal_theory():
    rng = np.random.default_rng(2)
    x = rng.normal(3.0, 2.0, size=4000)
    s = S.summarize(x, per_seed=False, n_resamples=4000)
    half = 1.959964 * x.std(ddof=1) / math.sqrt(x.size)
    assert s.mean == pytest.approx(x.mean())
    assert (s.ci[1] - s.ci[0]) / 2 == pytest.approx(half, rel=0.08)
    assert s.n_seeds == 0 and s.n_episodes == 4000


def test_one_seed_has_no_interval_and_is_not_faked():
    s = S.summarize(np.ones((1, 50)) * 0.3, per_seed=True)
    assert s.ci is None and s.mean == pytest.approx(0.3)
    assert s.to_json()["ci"] is None and s.to_json()["n_seeds"] == 1


def test_seed_spread_widens_the_interval_beyond_the_episode_spread():
    """With a large seed effect the interval reflects it: an episode-only bootstrap of the
    same numbers would be far too narrow."""
    rng = np.random.default_rng(3)
    x = _hierarchical(rng, 6, 50, tau=1.0, sigma=0.1)
    two = S.stratified_bootstrap(x, n_resamples=2000)
    flat = S.stratified_bootstrap(x.reshape(-1, 1), n_resamples=2000)
    assert (two[1] - two[0]) > 5 * (flat[1] - flat[0])


def test_paired_difference_cancels_the_shared_episode_effect():
    rng = np.random.default_rng(4)
    episode = rng.normal(0, 5.0, size=40)  # huge, shared by both policies (paired seeds)
    base = 10 + episode
    learned = base[None, :] + 0.1 + rng.normal(0, 0.01, size=(3, 40))
    d = S.paired_difference(learned, base)
    assert d.mean == pytest.approx(0.1, abs=0.01)
    assert 0.0 < d.ci[0] < 0.1 < d.ci[1] < 0.2
    # unpaired, the same data could not tell the policies apart
    unpaired = S.stratified_bootstrap(learned - base.mean())
    assert unpaired[0] < 0.0
    with pytest.raises(ValueError, match="same episodes"):
        S.paired_difference(learned, base[:-1])


def test_survival_auc_by_hand():
    m = [0.0, 0.5, 1.0, 2.0]
    assert S.survival_auc([1, 1, 1, 1], m) == pytest.approx(1.0)
    assert S.survival_auc([0, 0, 0, 0], m) == pytest.approx(0.0)
    # survives up to 1x: trapezoids 0.5 + 0.5 + 0.5 (last half-interval) over the range 2
    assert S.survival_auc([1, 1, 1, 0], m) == pytest.approx((0.5 + 0.5 + 0.5) / 2.0)
    per_episode = S.survival_auc([[1, 1, 1, 1], [1, 0, 0, 0]], m)
    assert per_episode.tolist() == pytest.approx([1.0, 0.25 / 2.0])
    with pytest.raises(ValueError, match="increasing"):
        S.survival_auc([1, 1], [1.0, 0.0])


@pytest.mark.parametrize("bad", [[], [[np.nan, 1.0]], np.zeros((2, 2, 2))])
def test_bad_tables_are_refused(bad):
    with pytest.raises(ValueError):
        S.summarize(bad)
