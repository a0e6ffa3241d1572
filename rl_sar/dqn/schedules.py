"""The exploration schedule of paper section 4.4."""

from __future__ import annotations

import math


def exponential_epsilon(t: int, eps_start: float, eps_min: float, decay: float) -> float:
    """epsilon_t = max(epsilon_min, epsilon_0 * exp(-lambda * t)), t counted in transitions."""
    if t < 0:
        raise ValueError(f"t must be >= 0, got {t}")
    return max(eps_min, eps_start * math.exp(-decay * t))
