"""Aggregates over seeds: median, interquartile mean, stratified bootstrap intervals.

Written by hand after rliable (Agarwal et al. 2021, "Deep RL at the edge of the statistical
precipice"), the field's reference: its IQM is ``scipy.stats.trim_mean(scores, 0.25, axis=None)``
and its intervals are percentile intervals of a bootstrap that resamples runs within each task
(stratified). rliable itself is not a dependency: it pulls in arch, pandas and seaborn for two
functions of a few lines each, and the tests check these against hand-computed numbers.

Scores are an array of shape ``(runs,)`` or ``(runs, tasks)``: here a run is a seed and a task is
one test set (training sweeps: the test set; evaluation sweeps: one compass direction).
"""

from __future__ import annotations

import numpy as np

IQM_CUT = 0.25


def _as_scores(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty (runs,) or (runs, tasks) array, got shape {np.shape(scores)}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"scores must be finite, got {x.ravel().tolist()}")
    return x


def trimmed_mean(values: np.ndarray, cut: float = IQM_CUT) -> np.ndarray:
    """Mean of the middle values along the last axis, ``int(cut * n)`` dropped at each end (scipy's trim_mean)."""
    values = np.sort(np.asarray(values, dtype=float), axis=-1)
    n = values.shape[-1]
    k = int(cut * n)
    return values[..., k:n - k].mean(axis=-1)


def iqm(scores) -> float:
    """Interquartile mean over all runs and tasks: the mean of the middle 50 % of the scores."""
    return float(trimmed_mean(_as_scores(scores).ravel()))


def median(scores) -> float:
    """Median over all runs and tasks."""
    return float(np.median(_as_scores(scores)))


_STATISTICS = {
    "iqm": lambda flat: trimmed_mean(flat),
    "median": lambda flat: np.median(flat, axis=-1),
    "mean": lambda flat: flat.mean(axis=-1),
}


def bootstrap_ci(scores, rng: np.random.Generator, statistic: str = "iqm", reps: int = 10_000,
                 confidence: float = 0.95) -> tuple[float, float]:
    """Percentile interval of ``statistic`` over a stratified bootstrap of the runs.

    Each replicate draws, for every task on its own, as many runs as it has with replacement
    (rliable's ``StratifiedBootstrap``), and computes the statistic over all the drawn scores.
    """
    if statistic not in _STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(_STATISTICS)}, got {statistic!r}")
    if not isinstance(reps, int) or reps <= 0:
        raise ValueError(f"reps must be an integer > 0, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    x = _as_scores(scores)
    runs, tasks = x.shape
    idx = rng.integers(0, runs, size=(reps, runs, tasks))
    drawn = np.take_along_axis(x[None, :, :], idx, axis=1).reshape(reps, runs * tasks)
    values = _STATISTICS[statistic](drawn)
    alpha = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(values, [alpha, 100.0 - alpha])
    return float(lo), float(hi)


def summarize(scores, rng: np.random.Generator, reps: int = 10_000, confidence: float = 0.95) -> dict:
    """Median, IQM and the bootstrap interval of the IQM, with the number of runs."""
    x = _as_scores(scores)
    lo, hi = bootstrap_ci(x, rng, "iqm", reps, confidence)
    return {"n": int(x.shape[0]), "median": median(x), "iqm": iqm(x), "ci": [lo, hi]}
