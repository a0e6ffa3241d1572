"""Compass directions: reading the story's direction and finding the boundary target (paper 6.3).

World frame: +X is east, +Y is north, +Z is up, so north is (0, 1, 0) and north-east is
(1/sqrt 2, 1/sqrt 2, 0). The paper's Navigator "extracts a dominant direction, computes a
boundary target within +-50 m"; if no direction is found it defaults to north (paper 5.2,
"Default Direction").

Rule for a story naming several directions: the first one mentioned wins. A dispatcher
usually states the search area first ("search north-east of the dam, the road runs south"),
and "first" is a rule a reader can predict; every mention is kept in ``DirectionParse.mentions``.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field

import numpy as np

logger = logging.getLogger(__name__)

_D = 1.0 / math.sqrt(2.0)

# Canonical name -> (abbreviation, unit vector in the world frame).
DIRECTIONS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "north": ("N", (0.0, 1.0, 0.0)),
    "northeast": ("NE", (_D, _D, 0.0)),
    "east": ("E", (1.0, 0.0, 0.0)),
    "southeast": ("SE", (_D, -_D, 0.0)),
    "south": ("S", (0.0, -1.0, 0.0)),
    "southwest": ("SW", (-_D, -_D, 0.0)),
    "west": ("W", (-1.0, 0.0, 0.0)),
    "northwest": ("NW", (-_D, _D, 0.0)),
}
DEFAULT_DIRECTION = "north"

# Suffixes that keep a compass word a direction: northern, northerly, northward(s), northbound.
_SUFFIX = r"(?:ern|erly|wards?|bound)?"
# "north-east", "north east", "northeast", "north – east", "north_east".
_JOIN = r"(?:\s*[\-\u2010-\u2015_]\s*|\s+)?"


def _word_pattern(name: str) -> re.Pattern[str]:
    if name in ("north", "south", "east", "west"):
        body = name + _SUFFIX
    else:
        first, second = name[:5], name[5:]  # "north"/"south" + "east"/"west"
        body = first + _JOIN + second + _SUFFIX
    return re.compile(r"\b" + body + r"\b", re.IGNORECASE)


def _abbreviation_pattern(abbr: str) -> re.Pattern[str]:
    # Case-sensitive and standalone, so the "ne" in "near" or a lowercase "n" never match,
    # nor the "S" of "U.S." or "IT'S" (a letter, digit, dot or apostrophe before it excludes it).
    dotted = r"\.?".join(abbr) + r"\.?"  # NE, N.E., N.E
    return re.compile(r"(?<![A-Za-z0-9.'\u2019])" + dotted + r"(?![A-Za-z0-9'\u2019])")


_PATTERNS: list[tuple[str, re.Pattern[str]]] = []
for _name, (_abbr, _vec) in DIRECTIONS.items():
    _PATTERNS.append((_name, _word_pattern(_name)))
    _PATTERNS.append((_name, _abbreviation_pattern(_abbr)))


@dataclass(frozen=True)
class Mention:
    """One direction phrase found in a story."""

    direction: str
    """Canonical direction name, e.g. northeast."""
    text: str
    """The matched phrase as written."""
    start: int
    """Character offset of the phrase in the story."""


@dataclass(frozen=True)
class DirectionParse:
    """The direction read from a story."""

    direction: str
    """Canonical name of the chosen direction."""
    vector: np.ndarray = field(repr=False)
    """Unit vector (3,) of the direction in the world frame."""
    found: bool
    """False when the story named no direction and the default (north) was used."""
    mentions: tuple[Mention, ...] = ()
    """Every direction phrase found, in story order."""


def direction_vector(name: str) -> np.ndarray:
    """Unit vector (3,) of a canonical direction name."""
    try:
        return np.array(DIRECTIONS[name][1], dtype=float)
    except KeyError:
        raise ValueError(f"unknown direction {name!r}; expected one of {sorted(DIRECTIONS)}") from None


def find_mentions(story: str) -> list[Mention]:
    """Every direction phrase in ``story``, in order; at one position the longest phrase wins.

    The longest-match rule is what makes a diagonal win over its components:
    "north-east" matches both north (5 characters) and north-east (10) at the same offset.
    """
    candidates: list[tuple[int, int, str, str]] = []
    for name, pattern in _PATTERNS:
        for m in pattern.finditer(story):
            candidates.append((m.start(), -(m.end() - m.start()), name, m.group(0)))
    candidates.sort()
    mentions: list[Mention] = []
    covered_until = -1
    for start, neg_len, name, text in candidates:
        if start < covered_until:
            continue  # inside a longer phrase already taken ("east" inside "north-east")
        mentions.append(Mention(direction=name, text=text, start=start))
        covered_until = start - neg_len
    return mentions


def parse_direction(story: str) -> DirectionParse:
    """Read the mission direction from a story (paper 6.3); the first direction mentioned wins.

    Raises ValueError on an empty story. With no direction found, returns north with
    ``found=False`` and logs a warning (paper 5.2, "Default Direction").
    """
    if not isinstance(story, str) or not story.strip():
        raise ValueError(f"story must be a non-empty text, got {story!r}")
    mentions = find_mentions(story)
    if not mentions:
        logger.warning("no direction in story %r; defaulting to %s", story, DEFAULT_DIRECTION)
        return DirectionParse(DEFAULT_DIRECTION, direction_vector(DEFAULT_DIRECTION), False, ())
    chosen = mentions[0].direction
    others = sorted({m.direction for m in mentions} - {chosen})
    if others:
        logger.info("story names several directions %s; the first mentioned, %s, is used",
                    [m.text for m in mentions], chosen)
    return DirectionParse(chosen, direction_vector(chosen), True, tuple(mentions))


def boundary_target(start: np.ndarray, vector: np.ndarray, bounds_m: float, altitude_m: float) -> np.ndarray:
    """The point where the ray from ``start`` along ``vector`` meets the square |x|,|y| = bounds_m.

    ``start`` must lie inside the square (ValueError otherwise). The crossing coordinate is
    clipped onto the square so that rounding never puts the target a hair outside it.
    """
    p = np.asarray(start, dtype=float).reshape(-1)
    v = np.asarray(vector, dtype=float).reshape(-1)
    if p.shape[0] < 2 or not np.all(np.isfinite(p[:2])):
        raise ValueError(f"start must be a finite (x, y[, z]) position, got {start!r}")
    if np.any(np.abs(p[:2]) > bounds_m):
        raise ValueError(f"start {p[:2].tolist()} lies outside the +-{bounds_m} m square")
    if not np.isclose(np.hypot(v[0], v[1]), 1.0):
        raise ValueError(f"vector must be a horizontal unit vector, got {vector!r}")
    reach = [(math.copysign(bounds_m, v[i]) - p[i]) / v[i] for i in (0, 1) if abs(v[i]) > 1e-12]
    t = min(reach)
    xy = np.clip(p[:2] + v[:2] * t, -bounds_m, bounds_m)
    return np.array([xy[0], xy[1], altitude_m], dtype=float)
