"""The offline planner: the answer an ideal LLM would give, computed from the prompt's numbers.

It needs no network and no key, so it is ``eval.py``'s default planner, the navigator's fallback
when the LLM fails (paper 5.2, "Fallback Strategies") and what the tests fly. It reads the
request's ``context`` (the numbers the prompt was filled from), not the prompt text, and
returns JSON text, so its replies go through the same validator as a model's.

Waypoints: along the direction at ``spacing_m``, the last one exactly at the segment end, as
the segment prompt asks ("Each subsequent waypoint advances another {spacing}m ... Last waypoint
advances {segment_dist}m total"). Stuck: always ``skip``, the option the paper's prompt marks
"recommended if obstacle blocks path"; an offline rule cannot tell a blocked waypoint from a
slow one, and skipping is the choice that cannot loop forever.
"""

from __future__ import annotations

import json
import math

import numpy as np

from rl_sar.llm.backend import LLMReply, LLMRequest


def hop_distances(segment_dist: float, spacing: float, min_hop: float) -> list[float]:
    """Distances from the segment start of each waypoint: spacing, 2 spacing, ..., segment_dist.

    A remainder shorter than ``min_hop`` is merged into the hop before it, so that no hop is
    too short for the DQN to count as a move (the last hop is then at most spacing + min_hop).
    """
    if not (segment_dist > 0 and spacing > 0):
        raise ValueError(f"segment_dist and spacing must be > 0, got {segment_dist}, {spacing}")
    n = max(1, math.ceil(segment_dist / spacing - 1e-9))
    if n > 1 and segment_dist - (n - 1) * spacing < min_hop:
        n -= 1
    return [i * spacing for i in range(1, n)] + [segment_dist]


class OfflinePlanner:
    """Deterministic backend: geometry in, the ideal JSON reply out."""

    name = "offline"
    model = "offline-planner"

    def __repr__(self) -> str:
        return "OfflinePlanner()"

    def complete(self, request: LLMRequest) -> LLMReply:
        if request.kind == "stuck":
            text = json.dumps({"decision": "skip"})
        else:
            text = json.dumps({"waypoints": [list(map(float, p)) for p in self.waypoints(request.context)]})
        return LLMReply(text=text, latency_s=0.0, backend=self.name, model=self.model,
                        request_body={"messages": [dict(m) for m in request.messages]})

    @staticmethod
    def waypoints(context: dict) -> list[np.ndarray]:
        """The ideal waypoints of a segment/waypoints request's context."""
        try:
            origin = np.asarray(context["line_point"], dtype=float)
            end = np.asarray(context["segment_end"], dtype=float)
            vector = np.asarray(context["vector"], dtype=float)
            spacing = float(context["spacing_m"])
            num_wp = int(context["num_wp"])
            altitude = float(context["altitude_m"])
        except KeyError as exc:
            raise ValueError(f"waypoint request context lacks {exc}; got keys {sorted(context)}") from None
        points = [origin + vector * (i * spacing) for i in range(1, num_wp)] + [end]
        return [np.array([p[0], p[1], altitude]) for p in points]
