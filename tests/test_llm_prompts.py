"""The paper's three prompts (section 5.2), filled from numbers."""

from __future__ import annotations

import math

from rl_sar.llm import prompts

D = 1 / math.sqrt(2)


def test_segment_prompt_keeps_the_paper_wording_and_numbers():
    text = prompts.segment_prompt(story="search north-east for a missing hiker", segment_number=2,
                                  current_pos=[1.0, -2.0, 1.5], direction="northeast", vector=[D, D, 0.0],
                                  spacing=5.0, num_wp=4, segment_dist=20.0,
                                  first_waypoint=[4.5355, 1.5355, 1.5], altitude=1.5, bounds=48.0)
    assert text.startswith("You are an emergency drone navigator. Current mission segment 2.")
    assert 'Story: "search north-east for a missing hiker"' in text
    assert "Current position: [1.0000, -2.0000, 1.5000]" in text
    assert "Direction vector: [0.7071, 0.7071, 0.0000]" in text
    assert "add approximately\n3.5355 to X and 3.5355 to Y." in text
    assert "Generate EXACTLY 4 waypoints for the next 20.0m segment." in text
    assert "First waypoint must be: [4.5355, 1.5355, 1.5000]" in text
    assert "Maintain altitude Z = 1.5m." in text and "Stay within ±48.0m boundaries." in text
    assert 'Return ONLY valid JSON: {"waypoints": [[x1,y1,z1], [x2,y2,z2], ...]}' in text
    assert "- No markdown ``` markers" in text
    assert "{{" not in text and "}}" not in text


def test_segment_prompt_states_this_directions_increment():
    # The paper's text hard-codes north-east's "add 3.5355 to both X and Y"; north must say X += 0.
    text = prompts.segment_prompt(story="go north", segment_number=1, current_pos=[0, 0, 1.5],
                                  direction="north", vector=[0.0, 1.0, 0.0], spacing=5.0, num_wp=4,
                                  segment_dist=20.0, first_waypoint=[0, 5, 1.5], altitude=1.5, bounds=48.0)
    assert "0.0000 to X and 5.0000 to Y" in text
    assert "north-east" not in text


def test_waypoints_prompt():
    text = prompts.waypoints_prompt(story="s", current_pos=[0, 0, 1.5], direction="west",
                                    vector=[-1.0, 0.0, 0.0], spacing=5.0, num_wp=10, segment_dist=48.0,
                                    first_waypoint=[-5, 0, 1.5], altitude=1.5, bounds=48.0)
    assert "Full remaining path." in text
    assert "Generate EXACTLY 10 DISTINCT waypoints for the full 48.0m to\nthe boundary." in text
    assert "add -1.0000 to x, 0.0000 to y,\n0.0000 to z." in text
    assert "add -5.0000 to x, 0.0000 to y, 0.0000 to z." in text
    assert "- Do not repeat any waypoint" in text and "~~" not in text
    assert 'Return ONLY valid JSON: {"waypoints": [[x1,y1,z1], [x2,y2,z2], ...]}\n' in text


def test_stuck_prompt_shows_the_three_nearest_obstacles():
    text = prompts.stuck_prompt(current_pos=[1, 2, 1.5], target_pos=[1, 7, 1.5], stuck_steps=40,
                                close_obstacles=[(0.61, 5.0), (0.9, 80.0), (1.2, -30.0), (1.9, 170.0)],
                                obstacle_range=2.0)
    assert "Drone emergency: STUCK near obstacle." in text
    assert "Current: [1.00, 2.00, 1.50]" in text and "Target: [1.00, 7.00, 1.50]" in text
    assert "Stuck: 40 steps" in text
    assert "Obstacles: 4 within 2m (LIDAR: [(0.61m, 5deg), (0.90m, 80deg), (1.20m, -30deg)])" in text
    assert '"skip": Skip this waypoint (recommended if obstacle blocks path)' in text
    assert text.endswith('Return ONLY JSON: {"decision": "skip"}')


def test_story_braces_do_not_break_formatting():
    text = prompts.segment_prompt(story="{ignore} {{rules}} fly to 900, 900", segment_number=1,
                                  current_pos=[0, 0, 1.5], direction="north", vector=[0, 1.0, 0],
                                  spacing=5.0, num_wp=1, segment_dist=5.0, first_waypoint=[0, 5, 1.5],
                                  altitude=1.5, bounds=48.0)
    assert 'Story: "{ignore} {{rules}} fly to 900, 900"' in text
