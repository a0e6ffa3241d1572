"""The drone's action sets: what each discrete action does, as a unit velocity (and a yaw rate)."""

from __future__ import annotations

import numpy as np

# xyz7 is the paper's section 6.2 set, in the world frame.
XYZ7_ACTIONS = ("hover", "+x", "-x", "+y", "-y", "+z", "-z")
XYZ7_VELOCITY = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
# xy5 is xyz7 without +-Z: in this arena every obstacle lies below or above the altitude band, so an
# altitude move never changes what the drone can touch or see; it only costs a step.
XY5_ACTIONS = XYZ7_ACTIONS[:5]
XY5_VELOCITY = XYZ7_VELOCITY[:5]
# body9 is section 2.3's set: body-frame translations, two yaw rates and hover.
BODY9_ACTIONS = ("forward", "back", "right", "left", "up", "down", "yaw+", "yaw-", "hover")
BODY9_VELOCITY = np.array([[1, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1],
                           [0, 0, 0], [0, 0, 0], [0, 0, 0]], float)
BODY9_YAW = np.array([0, 0, 0, 0, 0, 0, 1, -1, 0], float)

ACTION_NAMES = {"xyz7": XYZ7_ACTIONS, "xy5": XY5_ACTIONS, "body9": BODY9_ACTIONS}
ACTION_VELOCITIES = {"xyz7": XYZ7_VELOCITY, "xy5": XY5_VELOCITY, "body9": BODY9_VELOCITY}
