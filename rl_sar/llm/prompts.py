"""The paper's three prompts (section 5.2): segment generation, waypoint generation, stuck resolution.

The wording is the paper's. The templates are filled from numbers only; the story is the one
free text and sits inside quotes, where it cannot change what the validator accepts. Three
fixes, each where the printed prompt would mislead a model (marked "Fix:" below):

1. The segment prompt says "add approximately {spacing/sqrt 2} to both X and Y coordinates
   (for north-east)" whatever the direction; for north that tells the model to drift east.
   We state the per-axis increment of the actual direction.
2. The waypoint prompt's rule "No markdown `~~` markers" is a typesetting slip for the
   triple backticks of the segment prompt.
3. The printed JSON examples mix f-string brace escapes (``{{``, ``]}}``); we render the
   single braces the model was meant to see.

Numbers are printed with 4 decimals, as the paper's first-waypoint line does.
"""

from __future__ import annotations

from typing import Sequence

SEGMENT_TEMPLATE = """\
You are an emergency drone navigator. Current mission segment {segment_number}.

Story: "{story}"

Current position: {current_pos}
Direction: {direction}
Direction vector: {vector}

To advance {spacing}m in direction {direction}, add approximately
{step_x:.4f} to X and {step_y:.4f} to Y.

Generate EXACTLY {num_wp} waypoints for the next {segment_dist:.1f}m segment.

First waypoint must be: {first_waypoint}
Each subsequent waypoint advances another {spacing}m in the same direction.

Last waypoint advances {segment_dist:.1f}m total from current position.

Maintain altitude Z = {altitude}m.
Stay within ±{bounds}m boundaries.

Return ONLY valid JSON: {{"waypoints": [[x1,y1,z1], [x2,y2,z2], ...]}}

RULES:
- No markdown ``` markers
- No extra text
- Waypoints must progress exactly in the direction
- Use the exact coordinates provided for the first waypoint"""

WAYPOINTS_TEMPLATE = """\
You are an emergency drone navigator. Full remaining path.

Story: "{story}"

Current position: {current_pos}
Direction: {direction}
Direction vector: {vector}

Generate EXACTLY {num_wp} DISTINCT waypoints for the full {segment_dist:.1f}m to
the boundary.

The direction vector {vector} means for each step, add {vx:.4f} to x, {vy:.4f} to y,
{vz:.4f} to z.

First waypoint must be: {first_waypoint}

Each subsequent waypoint advances exactly {spacing}m in the same direction:
add {step_x:.4f} to x, {step_y:.4f} to y, {step_z:.4f} to z.

Last waypoint advances {segment_dist:.1f}m total from current position.

Maintain altitude Z = {altitude}m.
Stay within ±{bounds}m boundaries.

Return ONLY valid JSON: {{"waypoints": [[x1,y1,z1], [x2,y2,z2], ...]}}

RULES:
- No markdown ``` markers
- No extra text
- Waypoints must progress exactly in the direction vector
- Use the exact coordinates provided for the first waypoint
- All waypoints must be unique and distinct
- Do not repeat any waypoint"""

STUCK_TEMPLATE = """\
Drone emergency: STUCK near obstacle.

Current: {current_pos}
Target: {target_pos}
Stuck: {stuck_steps} steps
Obstacles: {n_obstacles} within {obstacle_range:g}m (LIDAR: {closest})

Cannot progress. Decision?

Options:
- "skip": Skip this waypoint (recommended if obstacle blocks path)
- "abort": End mission
- "continue": Keep trying

Return ONLY JSON: {{"decision": "skip"}}"""


def fmt_point(p: Sequence[float], decimals: int = 4) -> str:
    """``[x, y, z]`` with a fixed number of decimals."""
    return "[" + ", ".join(f"{float(c):.{decimals}f}" for c in p) + "]"


def segment_prompt(*, story: str, segment_number: int, current_pos: Sequence[float], direction: str,
                   vector: Sequence[float], spacing: float, num_wp: int, segment_dist: float,
                   first_waypoint: Sequence[float], altitude: float, bounds: float) -> str:
    """The segment generation prompt (paper 5.2), for one segment of ``segment_dist`` m."""
    # Fix 1: the increment of this direction, not north-east's.
    return SEGMENT_TEMPLATE.format(
        segment_number=segment_number, story=story, current_pos=fmt_point(current_pos),
        direction=direction, vector=fmt_point(vector), spacing=_num(spacing),
        step_x=vector[0] * spacing, step_y=vector[1] * spacing, num_wp=num_wp,
        segment_dist=segment_dist, first_waypoint=fmt_point(first_waypoint),
        altitude=_num(altitude), bounds=_num(bounds))


def waypoints_prompt(*, story: str, current_pos: Sequence[float], direction: str, vector: Sequence[float],
                     spacing: float, num_wp: int, segment_dist: float, first_waypoint: Sequence[float],
                     altitude: float, bounds: float) -> str:
    """The waypoint generation prompt (paper 5.2): the full remaining path to the boundary."""
    return WAYPOINTS_TEMPLATE.format(
        story=story, current_pos=fmt_point(current_pos), direction=direction, vector=fmt_point(vector),
        vx=vector[0], vy=vector[1], vz=vector[2], spacing=_num(spacing),
        step_x=vector[0] * spacing, step_y=vector[1] * spacing, step_z=vector[2] * spacing,
        num_wp=num_wp, segment_dist=segment_dist, first_waypoint=fmt_point(first_waypoint),
        altitude=_num(altitude), bounds=_num(bounds))


def stuck_prompt(*, current_pos: Sequence[float], target_pos: Sequence[float], stuck_steps: int,
                 close_obstacles: Sequence[tuple[float, float]], obstacle_range: float) -> str:
    """The stuck-resolution prompt (paper 5.2).

    ``close_obstacles`` are (distance_m, bearing_deg) pairs, nearest first; the three
    nearest are shown, as the paper's ``close_obstacles[:3]``.
    """
    closest = "[" + ", ".join(f"({float(d):.2f}m, {float(b):.0f}deg)" for d, b in close_obstacles[:3]) + "]"
    return STUCK_TEMPLATE.format(
        current_pos=fmt_point(current_pos, 2), target_pos=fmt_point(target_pos, 2),
        stuck_steps=int(stuck_steps), n_obstacles=len(close_obstacles), obstacle_range=obstacle_range,
        closest=closest)


def _num(x: float) -> str:
    # 5.0 -> "5.0", 1.5 -> "1.5": as Python printed the paper's config numbers.
    return repr(float(x))
