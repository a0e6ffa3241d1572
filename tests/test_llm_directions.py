"""Reading the story's direction, and the boundary target (paper 6.3)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rl_sar.llm.directions import DIRECTIONS, boundary_target, direction_vector, parse_direction

PHRASINGS = [
    ("search north-east for a missing hiker", "northeast"),
    ("Search northeast of the dam", "northeast"),
    ("head north east", "northeast"),
    ("North East quadrant", "northeast"),
    ("NE sector", "northeast"),
    ("hiker last seen N.E. of camp", "northeast"),
    ("the northeastern woods", "northeast"),
    ("the north-eastern slope", "northeast"),
    ("north–east ridge", "northeast"),
    ("look to the east of the lake", "east"),
    ("fly eastward", "east"),
    ("fly eastwards now", "east"),
    ("the east side of the village", "east"),
    ("EAST", "east"),
    ("a child lost in the Southern forest", "south"),
    ("going south-west", "southwest"),
    ("SW corner", "southwest"),
    ("southwesterly track", "southwest"),
    ("South East", "southeast"),
    ("SE", "southeast"),
    ("the western ridge", "west"),
    ("W of the river", "west"),
    ("head north-west", "northwest"),
    ("NW", "northwest"),
    ("northbound trail", "north"),
    ("N", "north"),
    ("northerly winds, climber missing", "north"),
    # Several directions: the first mentioned wins.
    ("search north-east of the dam, the road runs south", "northeast"),
    ("west first, then north", "west"),
    ("from the SE gate go north", "southeast"),
]


@pytest.mark.parametrize("story, expected", PHRASINGS)
def test_phrasings(story, expected):
    parse = parse_direction(story)
    assert parse.direction == expected and parse.found


@pytest.mark.parametrize("story", [
    "a hiker is missing near the river",       # "ne" inside "near": no match
    "find the one in need",                     # "ne", "n" inside words
    "northampton search",                       # a place name, not a direction
    "The U.S. ranger asked IT'S PERSONNEL",    # "S" inside abbreviations
    "ne sw nw se n e s w",                      # lowercase abbreviations are words, not directions
    "Easter parade lost child",
])
def test_no_direction_defaults_to_north_with_a_warning(story, caplog):
    with caplog.at_level(logging.WARNING, logger="rl_sar.llm.directions"):
        parse = parse_direction(story)
    assert parse.direction == "north" and not parse.found
    np.testing.assert_allclose(parse.vector, [0, 1, 0])
    assert "defaulting to north" in caplog.text


@pytest.mark.parametrize("story", ["", "   ", "\n\t"])
def test_empty_story_raises(story):
    with pytest.raises(ValueError, match="story"):
        parse_direction(story)


def test_diagonal_beats_its_components_and_mentions_are_kept():
    parse = parse_direction("North-East, then maybe east")
    assert parse.direction == "northeast"
    assert [(m.direction, m.text) for m in parse.mentions] == [("northeast", "North-East"), ("east", "east")]


def test_vectors_are_world_frame_units():
    assert direction_vector("north").tolist() == [0, 1, 0]
    assert direction_vector("east").tolist() == [1, 0, 0]
    np.testing.assert_allclose(direction_vector("northeast"), [0.7071, 0.7071, 0], atol=1e-4)
    np.testing.assert_allclose(direction_vector("southwest"), [-0.7071, -0.7071, 0], atol=1e-4)
    for name in DIRECTIONS:
        assert np.linalg.norm(direction_vector(name)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="up"):
        direction_vector("up")


def test_boundary_target_examples():
    np.testing.assert_allclose(boundary_target([0, 0, 1.5], direction_vector("north"), 48, 1.5), [0, 48, 1.5])
    np.testing.assert_allclose(boundary_target([0, 0, 1.5], direction_vector("northeast"), 48, 1.5), [48, 48, 1.5])
    np.testing.assert_allclose(boundary_target([10, 0, 1.2], direction_vector("northeast"), 48, 1.5),
                               [48, 38, 1.5])
    np.testing.assert_allclose(boundary_target([3, -2, 1.5], direction_vector("west"), 48, 1.5), [-48, -2, 1.5])


def test_boundary_target_rejects_a_start_outside():
    with pytest.raises(ValueError, match="49"):
        boundary_target([49, 0, 1.5], direction_vector("north"), 48, 1.5)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-48, 48), y=st.floats(-48, 48), name=st.sampled_from(sorted(DIRECTIONS)))
def test_boundary_target_is_on_the_square_along_the_direction(x, y, name):
    v = direction_vector(name)
    target = boundary_target([x, y, 1.5], v, 48.0, 1.5)
    assert max(abs(target[0]), abs(target[1])) == pytest.approx(48.0)
    assert np.all(np.abs(target[:2]) <= 48.0)
    travel = target[:2] - np.array([x, y])
    assert travel @ v[:2] >= -1e-9
    assert abs(travel[0] * v[1] - travel[1] * v[0]) < 1e-6  # on the ray
    assert target[2] == 1.5
    assert math.isfinite(float(np.linalg.norm(travel)))
