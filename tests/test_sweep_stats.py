"""The sweep report's statistics: median, IQM and the stratified bootstrap interval, against hand-computed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from rl_sar.sweep.stats import bootstrap_ci, iqm, median, summarize, trimmed_mean


def test_iqm_drops_a_quarter_at_each_end():
    # 8 values: int(0.25 * 8) = 2 dropped at each end, mean of 3, 4, 5, 6.
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # 5 values: one dropped at each end, so an outlier of 100 does not move it.
    assert iqm([0.5, 100.0, 0.6, 0.0, 0.7]) == pytest.approx(0.6)
    # 3 seeds: int(0.75) = 0, nothing dropped: the mean (as scipy.stats.trim_mean(x, 0.25)).
    assert iqm([0.2, 0.5, 0.8]) == pytest.approx(0.5)
    # runs x tasks: over all scores, as rliable's aggregate_iqm: middle of 1, 2, 3, 4 -> 2.5.
    assert iqm([[1, 4], [3, 2]]) == pytest.approx(2.5)
    assert trimmed_mean(np.array([[1, 2, 3, 10], [0, 0, 1, 1]])).tolist() == [2.5, 0.5]


def test_median_over_all_scores():
    assert median([0.9, 0.1, 0.5, 0.7]) == pytest.approx(0.6)
    assert median([[1, 2], [3, 10]]) == pytest.approx(2.5)


def test_bootstrap_of_two_seeds_matches_the_exact_resampling_distribution():
    # Resamples of (0, 1): means 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4: the 2.5 and 97.5
    # percentiles are 0 and 1.
    assert bootstrap_ci([0.0, 1.0], np.random.default_rng(0), "mean", reps=4000) == (0.0, 1.0)


def test_bootstrap_is_stratified_by_task():
    # Every run scores 0 on task A and 1 on task B: resampling runs within each task always draws
    # one 0 and one 1 per run, so the IQM is 0.5 in every replicate. Pooling the four scores
    # would give replicates anywhere from 0 to 1.
    assert bootstrap_ci([[0.0, 1.0], [0.0, 1.0]], np.random.default_rng(1)) == (0.5, 0.5)


def test_bootstrap_interval_contains_the_estimate_shrinks_with_seeds_and_repeats_with_its_seed():
    draws = np.random.default_rng(42).uniform(0.6, 1.0, size=64)
    few, many = draws[:4], draws
    lo4, hi4 = bootstrap_ci(few, np.random.default_rng(0))
    lo64, hi64 = bootstrap_ci(many, np.random.default_rng(0))
    assert lo4 <= iqm(few) <= hi4 and lo64 <= iqm(many) <= hi64
    assert hi64 - lo64 < 0.5 * (hi4 - lo4)
    assert bootstrap_ci(few, np.random.default_rng(7)) == bootstrap_ci(few, np.random.default_rng(7))
    assert bootstrap_ci([0.3, 0.3, 0.3], np.random.default_rng(0)) == (0.3, 0.3)


def test_summarize_names_its_parts():
    s = summarize([0.8, 0.9, 1.0, 0.7], np.random.default_rng(0), reps=2000)
    assert s["n"] == 4 and s["median"] == pytest.approx(0.85) and s["iqm"] == pytest.approx(0.85)
    assert s["ci"][0] <= 0.85 <= s["ci"][1]


@pytest.mark.parametrize("scores, match", [([], "non-empty"), ([0.5, float("nan")], "finite")])
def test_bad_scores_name_the_problem(scores, match):
    with pytest.raises(ValueError, match=match):
        iqm(scores)


def test_bad_bootstrap_settings_raise_with_the_value():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="'mode'"):
        bootstrap_ci([1.0], rng, statistic="mode")
    with pytest.raises(ValueError, match="reps must be an integer > 0, got 0"):
        bootstrap_ci([1.0], rng, reps=0)
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci([1.0], rng, confidence=1.5)
