"""Schedules: exploration (paper section 4.4) and the learning rate."""

from __future__ import annotations

import math


def exponential_epsilon(t: int, eps_start: float, eps_min: float, decay: float) -> float:
    """epsilon_t = max(epsilon_min, epsilon_0 * exp(-lambda * t)), t counted in transitions."""
    if t < 0:
        raise ValueError(f"t must be >= 0, got {t}")
    return max(eps_min, eps_start * math.exp(-decay * t))


def linear_anneal(t: int, start: float, end: float, horizon: int) -> float:
    """start + (end - start) * min(1, t / horizon): a straight line from start at t = 0 to end at the horizon, held after."""
    if t < 0:
        raise ValueError(f"t must be >= 0, got {t}")
    return start + (end - start) * min(1.0, t / horizon)


def linear_learning_rate(t: int, lr_start: float, lr_end: float | None, horizon: int) -> float:
    """alpha_t = alpha_0 + (alpha_end - alpha_0) * min(1, t / horizon); alpha_0 throughout when lr_end is None.

    A step size that shrinks as the policy settles: late updates refine it instead of moving it, so
    the greedy policy found by the middle of a run is still there at the end.
    """
    if lr_end is None:
        if t < 0:
            raise ValueError(f"t must be >= 0, got {t}")
        return lr_start
    return linear_anneal(t, lr_start, lr_end, horizon)
