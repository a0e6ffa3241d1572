"""SAREnv: the Gymnasium contract, LiDAR geometry, episode ends, rewards, bad input, arenas, vector env, camera.

Arena builds cost about 0.25 s at the default density, so most tests fly in
hand-made scenes (``reset(options={"world": World})``) or in sparse arenas;
only the tests about the default arena build it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import warnings

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from gymnasium.vector import AutoresetMode

import rl_sar
from rl_sar.config import EnvConfig
from rl_sar.env.actions import BODY9_ACTIONS, XYZ7_ACTIONS
from rl_sar.env.sar_env import SAREnv, observation_size
from rl_sar.env.sensors import CameraFrame
from rl_sar.env.vector import make_vector_env
from rl_sar.env.world import Obstacle, World

ENV_ID = rl_sar.ENV_ID
EMPTY = EnvConfig(obstacle_density=0.0)
SPARSE = EnvConfig(obstacle_density=0.05)
HOVER, PX, MX, PY, MY = (XYZ7_ACTIONS.index(a) for a in ("hover", "+x", "-x", "+y", "-y"))
BAND = (EMPTY.altitude_band_m[0] - EMPTY.drone_radius_m, EMPTY.altitude_band_m[1] + EMPTY.drone_radius_m)

# A post 1.5 m east of the origin and a 1 m x 1 m block whose north face is 1 m south of it.
POST = Obstacle("post", "cylinder", (1.5, 0.0, 1.5), radius=0.2, length=3.0)
BLOCK = Obstacle("crate", "box", (0.0, -1.5, 1.5), half_extents=(0.5, 0.5, 1.5))


def scene(*obstacles: Obstacle) -> World:
    return World.from_obstacles(EMPTY.half_size_m, obstacles, BAND)


def run(env, actions):
    """Step through ``actions``; returns the list of (obs, reward, terminated, truncated, info)."""
    out = []
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


def magenta(rgb: np.ndarray) -> np.ndarray:
    c = rgb.astype(int)
    return (c[..., 0] > 150) & (c[..., 2] > 150) & (c[..., 1] < 90)


@pytest.fixture(scope="module")
def dense_env():
    """One env in the default arena of seed 0 (the only default-density build most tests share)."""
    env = SAREnv(dataclasses.replace(EnvConfig(), arena_every=10_000, max_episode_steps=200))
    env.reset(seed=0)
    yield env
    env.close()


# --- Gymnasium contract --------------------------------------------------------------------------


def test_check_env_passes_unwrapped_and_through_make():
    # The render check is skipped: it would open render_mode="human", a GUI window; rgb_array is tested below.
    env = gym.make(ENV_ID)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "different from the unwrapped version": intended here
            check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_observations_stay_in_space_on_random_rollouts(dense_env):
    env = dense_env
    rng = np.random.default_rng(0)
    obs, _ = env.reset()
    lowest = 1.0
    for _ in range(400):
        assert obs.dtype == np.float32 and env.observation_space.contains(obs), obs
        lowest = min(lowest, float(obs[:-2].min()))
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            assert env.observation_space.contains(obs), obs
            obs, _ = env.reset()
    assert lowest < 0.5, "random flights in the default arena should come near obstacles"


def rollout(env, seed, n_steps=150):
    rng = np.random.default_rng(123)
    records = [env.reset(seed=seed)]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        records.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            records.append(env.reset())
    return records


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_same_seed_same_rollout_different_seed_different_arena():
    cfg = dataclasses.replace(EnvConfig(obstacle_density=0.1), arena_every=2, max_episode_steps=25)
    a, b, c = SAREnv(cfg), SAREnv(cfg), SAREnv(cfg)
    try:
        ra, rb = rollout(a, seed=11), rollout(b, seed=11)
        assert same(ra, rb)
        assert sum(1 for r in ra if len(r) == 2) >= 4, "the rollout should span several episodes and arenas"
        c.reset(seed=12)
        a.reset(seed=11)
        assert a.world.obstacles != c.world.obstacles
        assert not np.array_equal(a.world.circles, c.world.circles)
    finally:
        for env in (a, b, c):
            env.close()




@pytest.mark.parametrize("action_set", ["xy5", "body9"])
def test_step_into_writes_what_step_returns(action_set):
    """The vector envs' step (observation into a row, no info) is step() to the bit, previous action included."""
    cfg = dataclasses.replace(EnvConfig(action_set=action_set), arena_every=3, max_episode_steps=40)
    a, b = SAREnv(cfg, camera=False), SAREnv(cfg, camera=False)
    row = np.full(observation_size(cfg), 7.0, dtype=np.float32)  # garbage that must all be overwritten
    rng = np.random.default_rng(4)
    reasons = set()
    try:
        a.reset(seed=21)
        b.reset(seed=21)
        for t in range(300):
            if t % 8 == 0:  # straight flights of 8 steps: they hit things
                action = int(rng.integers(a.action_space.n))
            obs, reward, terminated, truncated, info = a.step(action)
            got = b.step_into(action, row)
            assert got == (reward, terminated, truncated, info.get("termination_reason"))
            assert obs.tobytes() == row.tobytes()
            if terminated or truncated:
                reasons.add(info["termination_reason"])
                a.reset()
                b.reset()
                row[:] = 7.0
        assert {"collision", "timeout"} <= reasons
    finally:
        a.close()
        b.close()

def test_a_lidar_only_env_flies_exactly_as_one_with_the_camera():
    """camera=False drops the renderer and the visual shapes; rays, contacts and so rollouts stay the same."""
    cfg = dataclasses.replace(EnvConfig(), arena_every=3, max_episode_steps=40)  # the dense default arena
    a, b = SAREnv(cfg), SAREnv(cfg, camera=False)
    try:
        ra, rb = rollout(a, seed=5), rollout(b, seed=5)
        assert same(ra, rb)
        assert any(len(r) > 2 and r[-1].get("termination_reason") == "collision" for r in ra), \
            "the rollout should include collisions"
        with pytest.raises(RuntimeError, match="camera=False"):
            b.camera_frame()
        b.reset(options={"victims": [tuple(b.world.sample_free(np.random.default_rng(0), 0.5)[0])]})
        b.reset()  # removes the victims of a client that draws nothing
    finally:
        a.close()
        b.close()
    with pytest.raises(ValueError, match="camera=False"):
        SAREnv(cfg, render_mode="rgb_array", camera=False)


@pytest.mark.parametrize("goal, angle, vector", [((-3.0, 0.0), -1.0, (-1.0, 0.0)), ((0.0, 4.0), 0.5, (0.0, 1.0)),
                                                 ((2.0, -2.0), -0.25, (math.sqrt(0.5), -math.sqrt(0.5)))])
def test_goal_bearing_as_an_angle_or_as_a_vector(goal, angle, vector):
    """The same goal: bearing / pi in one value, or (cos, sin) of the bearing in two; the rest is unchanged."""
    base = EnvConfig(obstacle_density=0.0, arena_size_m=20.0, goal_bearing="angle")
    a, v = SAREnv(base), SAREnv(dataclasses.replace(base, goal_bearing="vector"))
    try:
        n = base.n_rays
        oa, _ = a.reset(options={"start": (0.0, 0.0), "goal": goal})
        ov, _ = v.reset(options={"start": (0.0, 0.0), "goal": goal})
        assert v.observation_space.shape == (a.observation_space.shape[0] + 1,) == (observation_size(v.config),)
        assert oa[n + 1] == pytest.approx(angle, abs=1e-6)
        np.testing.assert_allclose(ov[n + 1:n + 3], vector, atol=1e-6)
        np.testing.assert_array_equal(oa[:n + 1], ov[:n + 1])  # LiDAR and distance
        np.testing.assert_array_equal(oa[n + 2:], ov[n + 3:])  # previous action
        oa, *_ = a.step(1)
        ov, *_ = v.step(1)
        np.testing.assert_array_equal(oa[n + 2:], ov[n + 3:])
        assert ov[n + 3:].sum() == 1.0 and v.observation_space.contains(ov)
    finally:
        a.close()
        v.close()
    with pytest.raises(ValueError, match="goal_bearing"):
        EnvConfig(goal_bearing="degrees")

# --- LiDAR ---------------------------------------------------------------------------------------


def ray_circle(o, d, centre, r):
    """Distance along unit ray d from o to a circle, or inf."""
    oc = o - centre
    b = oc @ d
    disc = b * b - (oc @ oc - r * r)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def ray_rect(o, d, lo, hi):
    """Distance along unit ray d from o to an axis-aligned rectangle [lo, hi], or inf (slab method)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2))
    tmax = np.nanmin(np.maximum(t1, t2))
    return tmin if tmax >= tmin >= 0 else math.inf


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2])
def test_lidar_reads_known_distances_and_one_when_nothing_in_range(yaw):
    cfg = dataclasses.replace(EMPTY, action_set="body9")  # body9: the rays turn with the body
    env = SAREnv(cfg)
    try:
        obs, info = env.reset(options={"world": scene(POST, BLOCK), "start": (0.0, 0.0), "goal": (-5.0, 0.0),
                                       "start_yaw": yaw})
        rays = obs[:cfg.n_rays] * cfg.lidar_range_m
        o = np.zeros(2)
        expected = []
        for k in range(cfg.n_rays):
            a = yaw + 2 * math.pi * k / cfg.n_rays
            d = np.array([math.cos(a), math.sin(a)])
            t = min(ray_circle(o, d, np.array(POST.position[:2]), POST.radius),
                    ray_rect(o, d, np.array([-0.5, -2.0]), np.array([0.5, -1.0])))
            expected.append(min(t, cfg.lidar_range_m))
        expected = np.array(expected)
        np.testing.assert_allclose(rays, expected, atol=0.01)
        np.testing.assert_allclose(info["lidar"], expected, atol=0.01)
        # The ray pointing at each obstacle in the world frame reads its distance.
        spacing = 2 * math.pi / cfg.n_rays
        east, south = round(-yaw / spacing) % cfg.n_rays, round((-math.pi / 2 - yaw) / spacing) % cfg.n_rays
        assert rays[east] == pytest.approx(1.3, abs=0.01)
        assert rays[south] == pytest.approx(1.0, abs=0.01)
        free = expected >= cfg.lidar_range_m
        assert free.sum() >= 25  # most rays see nothing
        np.testing.assert_allclose(obs[:cfg.n_rays][free], 1.0, atol=1e-6)
        np.testing.assert_allclose(env.lidar_angles[east] % (2 * math.pi), 0.0, atol=1e-9)
    finally:
        env.close()


# --- episode ends --------------------------------------------------------------------------------


@pytest.fixture()
def post_env():
    env = gym.make(ENV_ID, config=EMPTY)
    yield env
    env.close()


def assert_last_step_only(steps, reason, terminated):
    for _, _, te, tr, info in steps[:-1]:
        assert not te and not tr and "termination_reason" not in info
    _, _, te, tr, info = steps[-1]
    assert (te, tr) == (terminated, not terminated)
    assert info["termination_reason"] == reason


def test_collision_terminates(post_env):
    post_env.reset(options={"world": scene(POST), "start": (0.0, 0.0), "goal": (-5.0, 0.0)})
    steps = run(post_env, [PX] * 10)
    assert len(steps) == 4  # touches the post (surface at 1.3 m) when the centre passes 1.0 m
    assert_last_step_only(steps, "collision", terminated=True)
    assert steps[-1][4]["reward_terms"]["collision"] == EMPTY.collision_penalty < 0
    assert steps[-1][1] < 0


def test_success_terminates(post_env):
    post_env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (1.5, 0.0)})
    steps = run(post_env, [PX] * 10)
    assert len(steps) == 4
    assert_last_step_only(steps, "success", terminated=True)
    assert steps[-1][4]["distance"] < EMPTY.goal_radius_m
    assert steps[-1][4]["reward_terms"]["success"] == EMPTY.success_reward > 0
    assert steps[-1][4]["goal_reached"] and not any(info["goal_reached"] for *_, info in steps[:-1])


def test_a_step_that_passes_the_goal_succeeds_though_it_ends_outside_it(post_env):
    # The goal lies 0.49 m off the line flown: the step from x = 1.2 to 1.5 passes it at 0.49 m (inside
    # the 0.5 m radius) while both of its ends lie sqrt(0.15^2 + 0.49^2) = 0.512 m from it.
    post_env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (1.35, 0.49)})
    steps = run(post_env, [PX] * 10)
    assert len(steps) == 5
    assert_last_step_only(steps, "success", terminated=True)
    assert steps[-1][4]["distance"] == pytest.approx(math.hypot(0.15, 0.49)) and steps[-1][4]["distance"] > 0.5


def test_reaching_the_goal_need_not_end_the_episode():
    env = SAREnv(dataclasses.replace(EMPTY, terminate_on_goal=False, max_episode_steps=50))
    try:
        env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (1.5, 0.0)})
        steps = run(env, [PX] * 6)
        assert len(steps) == 6 and not any(te or tr for _, _, te, tr, _ in steps)
        assert [info["goal_reached"] for *_, info in steps] == [False, False, False, True, True, True]
        assert all("termination_reason" not in info for *_, info in steps)
    finally:
        env.close()


@pytest.mark.parametrize("start, action", [((49.0, 0.0), PX), ((-49.0, 0.0), MX), ((0.0, 49.0), PY),
                                           ((0.0, -49.0), MY)])
def test_leaving_the_arena_terminates(post_env, start, action):
    post_env.reset(options={"world": scene(), "start": start, "goal": (0.0, 0.0)})
    steps = run(post_env, [action] * 10)
    assert len(steps) == 3  # the sphere reaches the wall's plane when its centre passes 49.7 m
    assert_last_step_only(steps, "out_of_bounds", terminated=True)
    assert steps[-1][4]["reward_terms"]["collision"] < 0


def test_timeout_truncates_at_the_registered_limit(post_env):
    limit = gym.spec(ENV_ID).max_episode_steps
    post_env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (8.0, 0.0)})
    steps = run(post_env, [HOVER] * (limit + 5))
    assert len(steps) == limit
    assert_last_step_only(steps, "timeout", terminated=False)
    with pytest.raises(RuntimeError):
        post_env.unwrapped.step(HOVER)


def test_timeout_of_a_bare_env_follows_the_config():
    env = SAREnv(dataclasses.replace(EMPTY, max_episode_steps=7))
    try:
        env.reset(seed=1)
        steps = run(env, [HOVER] * 20)
        assert len(steps) == 7
        assert_last_step_only(steps, "timeout", terminated=False)
    finally:
        env.close()


# --- rewards -------------------------------------------------------------------------------------


def test_reward_terms_add_up_and_each_fires_somewhere():
    cfg = dataclasses.replace(EMPTY, step_penalty=-0.01)  # the step term is 0 by default
    env = gym.make(ENV_ID, config=cfg)
    try:
        _reward_terms_add_up_and_each_fires_somewhere(env, cfg)
    finally:
        env.close()


def _reward_terms_add_up_and_each_fires_somewhere(env, cfg):
    fired = {}
    seen = []

    def record(steps):
        for _, reward, _, _, info in steps:
            terms = info["reward_terms"]
            assert set(terms) >= {"progress", "proximity", "collision", "success", "step"}
            assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
            for k, v in terms.items():
                fired[k] = fired.get(k, False) or v != 0
            seen.append(terms)
        return steps

    # Straight at the goal in open space: every step gains one step length of progress, nothing else.
    env.reset(options={"world": scene(POST), "start": (0.0, 5.0), "goal": (6.0, 5.0)})
    open_flight = record(run(env, [PX] * 5))
    for _, reward, _, _, info in open_flight:
        assert info["reward_terms"]["progress"] == pytest.approx(cfg.step_length_m)
        assert info["reward_terms"]["proximity"] == 0 and info["reward_terms"]["step"] == cfg.step_penalty
        assert reward > 0
    assert not fired["proximity"] and not fired["collision"] and not fired["success"]
    # Flying away loses progress.
    assert record(run(env, [MX]))[0][4]["reward_terms"]["progress"] == pytest.approx(-cfg.step_length_m)

    # Into the post: proximity grows as it nears, then the collision penalty.
    env.reset(options={"world": scene(POST), "start": (0.0, 0.0), "goal": (-5.0, 0.0)})
    steps = record(run(env, [PX] * 10))
    prox = [info["reward_terms"]["proximity"] for *_, info in steps]
    assert prox[0] == 0 and prox[1] < 0 and prox[2] < prox[1]  # lidar 1.3-0.3 m: inside the 1 m threshold
    assert all(-cfg.proximity_penalty <= v <= 0 for v in prox)

    env.reset(options={"world": scene(POST), "start": (0.0, 0.0), "goal": (0.0, 1.2)})
    record(run(env, [PY] * 10))
    assert all(fired.values()), fired


def test_set_goal_restarts_progress(post_env):
    env = post_env.unwrapped
    env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (5.0, 0.0)})
    obs = env.set_goal((0.0, -8.0))
    n = EMPTY.n_rays  # [lidar | distance | cos, sin of the bearing | previous action]
    assert obs[n] == pytest.approx(0.8) and obs[n + 1] == pytest.approx(0.0, abs=1e-6)
    assert obs[n + 2] == pytest.approx(-1.0)  # the new goal is due south: bearing -90 degrees
    *_, info = env.step(HOVER)
    assert info["reward_terms"]["progress"] == 0 and np.allclose(info["goal"], (0.0, -8.0, EMPTY.altitude_m))


# --- bad input -----------------------------------------------------------------------------------


def test_bad_actions_goals_and_starts_raise_with_the_value():
    env = SAREnv(EMPTY)
    try:
        env.reset(options={"world": scene(POST), "start": (0.0, 0.0), "goal": (-4.0, 0.0)})
        for bad in (7, -1, 2.5):
            with pytest.raises(ValueError, match=str(bad)):
                env.step(bad)
        env.step(np.int64(PX))  # numpy integers are fine
        with pytest.raises(ValueError, match=r"goal \(60\.0, 0\.0\) is outside"):  # plain numbers, no np.float64
            env.reset(options={"goal": (60.0, 0.0)})
        with pytest.raises(ValueError, match="-70"):
            env.set_goal((0.0, -70.0))
        with pytest.raises(ValueError, match="altitude 5"):
            env.reset(options={"goal": (1.0, 1.0, 5.0)})
        with pytest.raises(ValueError, match="1.45"):
            env.reset(options={"start": (1.45, 0.0), "goal": (-4.0, 0.0)})  # inside the post
        with pytest.raises(ValueError, match="1.1"):
            env.reset(options={"start": (1.1, 0.0), "goal": (-4.0, 0.0)})  # touching it
        with pytest.raises(ValueError, match="1.5"):
            env.reset(options={"victims": [(1.5, 0.1)]})
        with pytest.raises(ValueError, match="velocity"):
            env.reset(options={"velocity": 3})
    finally:
        env.close()


@pytest.mark.parametrize("field, value, shown", [
    ("obstacle_density", -0.5, "-0.5"),
    ("proximity_threshold_m", 0.25, "0.25"),  # below the drone's radius: could never fire
    ("speed_mps", 20.0, "2.000"),             # 2 m a step jumps the 1 m goal
    ("n_rays", 0, "0"),
    ("arena_every", 0, "0"),
    ("collision_penalty", 5.0, "5.0"),
])
def test_bad_config_values_raise(field, value, shown):
    with pytest.raises(ValueError, match=f"{field}|{shown}") as exc:
        EnvConfig(**{field: value})
    assert shown in str(exc.value)


# --- arenas --------------------------------------------------------------------------------------


def test_arena_schedule(monkeypatch):
    env = SAREnv(dataclasses.replace(SPARSE, arena_every=2))
    builds = []
    build = env.sim.build
    monkeypatch.setattr(env.sim, "build", lambda world: (builds.append(world), build(world)))
    try:
        env.reset(seed=3)
        first = env.world
        assert env.arena_seed == 3 and len(builds) == 1
        env.reset()
        assert env.world is first and len(builds) == 1  # kept for arena_every episodes
        env.reset()
        assert env.world is not first and env.arena_seed != 3 and len(builds) == 2
        assert env.world.obstacles != first.obstacles
        env.reset(seed=4)
        assert env.arena_seed == 4 and len(builds) == 3  # a seed always builds its arena
        env.reset(seed=3)
        assert env.world.obstacles == first.obstacles and len(builds) == 4
        env.reset(options={"arena_seed": 4})
        assert env.arena_seed == 4 and len(builds) == 5
    finally:
        env.close()


def test_clearance_by_hand_around_a_post_and_a_turned_box():
    """World.clearance: distance to the nearest footprint (negative inside), circles and rotated boxes."""
    yaw = math.pi / 6
    box = Obstacle("crate", "box", (5.0, 0.0, 1.5), half_extents=(1.0, 0.5, 1.5), yaw=yaw)
    world = scene(POST, box)  # the post: r 0.2 at (1.5, 0)

    def on_box(u, v):  # a point given in the box's own frame (u along its 1 m half-extent)
        return [5.0 + u * math.cos(yaw) - v * math.sin(yaw), u * math.sin(yaw) + v * math.cos(yaw)]

    pts = np.array([[0.0, 0.0],        # 1.5 - 0.2 from the post
                    [1.5, 0.1],        # inside the post, 0.1 from its edge
                    on_box(0.0, 2.0),  # 1.5 beyond the box's long face
                    on_box(2.0, 1.5),  # off its corner (1, 0.5): sqrt(1 + 1)
                    on_box(1.6, 0.0),  # 0.6 beyond its short face
                    on_box(0.3, 0.4)])  # inside, 0.1 from the long face
    expected = [1.3, -0.1, 1.5, math.sqrt(2.0), 0.6, -0.1]
    np.testing.assert_allclose(world.clearance(pts), expected, atol=1e-12)
    np.testing.assert_allclose(world.clearance(pts.reshape(2, 3, 2)), np.reshape(expected, (2, 3)), atol=1e-12)
    assert world.clearance(np.array([EMPTY.half_size_m - 0.25, -40.0]))[()] == pytest.approx(0.25)  # the wall
    assert world.is_free(pts, 1.4).tolist() == [False, False, True, True, False, False]


def test_starts_and_goals_are_free_and_three_to_ten_metres_apart(dense_env):
    env, cfg = dense_env, dense_env.config
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(60):
            _, info = env.reset()
            start, goal = info["position"], info["goal"]
            assert env.world.clearance(start[:2]) > cfg.drone_radius_m + cfg.spawn_clearance_m
            assert env.world.clearance(goal[:2]) > cfg.drone_radius_m + cfg.spawn_clearance_m
            assert cfg.goal_distance_m[0] <= np.linalg.norm(goal - start) <= cfg.goal_distance_m[1]
            assert start[2] == goal[2] == cfg.altitude_m
            assert env.sim.drone_contacts() == []  # PyBullet agrees: the drone touches nothing
    env.reset(seed=0)


def test_goal_clearance_lets_goals_lie_next_to_obstacles_but_never_in_them():
    cfg = dataclasses.replace(EnvConfig(), goal_clearance_m=0.0)
    env = SAREnv(cfg)
    try:
        env.reset(seed=0)
        goal_clear, start_clear = [], []
        for _ in range(150):
            _, info = env.reset()
            goal_clear.append(float(env.world.clearance(info["goal"][:2])))
            start_clear.append(float(env.world.clearance(info["position"][:2])))
        margin = cfg.drone_radius_m + cfg.spawn_clearance_m
        assert min(goal_clear) > cfg.drone_radius_m  # the drone's sphere fits at every goal
        assert sum(c < margin for c in goal_clear) >= 10  # and some lie closer than a start may
        assert min(start_clear) > margin  # starts keep spawn_clearance_m
    finally:
        env.close()
    with pytest.raises(ValueError, match="goal_clearance_m"):
        EnvConfig(goal_clearance_m=-0.1)


def test_default_arena_blocks_straight_flights(dense_env):
    env = dense_env
    world, r, z = env.world, env.config.drone_radius_m, env.config.altitude_m
    lines = [((-49.0, c), (49.0, c)) for c in range(-45, 46, 5)] + [((c, -49.0), (c, 49.0)) for c in range(-45, 46, 5)]
    for a, b in lines:
        assert not world.segment_clear(a, b, margin=r), (a, b)
    # The simulator sees the same obstacles: a ray along each line stops before the far wall.
    hits = p.rayTestBatch([[*a, z] for a, _ in lines], [[*b, z] for _, b in lines], physicsClientId=env.sim.client)
    assert all(h[0] >= 0 and h[2] < 1.0 for h in hits)
    assert all(h[0] != env.sim.drone for h in hits)
    assert len(world.obstacles) > 500


# --- vector env ----------------------------------------------------------------------------------


def test_vector_env_same_step_autoreset():
    # the 38-d observation: with the previous action in it, the first hover would change the observation
    cfg = dataclasses.replace(SPARSE, max_episode_steps=5, previous_action=False)
    vec = make_vector_env(2, config=cfg)
    try:
        assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        obs, _ = vec.reset(seed=20)
        subs = [e.unwrapped for e in vec.envs]
        assert [s.arena_seed for s in subs] == [20, 21]
        assert subs[0].world.obstacles != subs[1].world.obstacles
        prev = obs
        for t in range(5):
            obs, rewards, terminated, truncated, info = vec.step(np.zeros(2, dtype=np.int64))
            if t < 4:
                assert not (terminated | truncated).any() and "final_obs" not in info
                np.testing.assert_array_equal(obs, prev)  # hovering changes nothing
        assert truncated.all() and not terminated.any()
        assert info["_final_obs"].all()
        for i in range(2):
            np.testing.assert_array_equal(info["final_obs"][i], prev[i])  # the episode's real last obs
            assert info["final_info"]["termination_reason"][i] == "timeout"
            assert not np.array_equal(obs[i], prev[i])  # the returned obs is a reset one ...
            assert subs[i]._steps == 0                  # ... from a fresh episode
            assert vec.observation_space.contains(obs)
        obs, *_ = vec.step(np.zeros(2, dtype=np.int64))
        assert [s._steps for s in subs] == [1, 1]  # SAME_STEP: the next step is a real transition
    finally:
        vec.close()


def test_async_vector_env_matches_sync():
    cfg = dataclasses.replace(SPARSE, max_episode_steps=4)
    actions = np.random.default_rng(5).integers(0, 5, size=(9, 2))
    results = []
    for mode in ("sync", "async"):
        vec = make_vector_env(2, config=cfg, mode=mode)
        try:
            out = [vec.reset(seed=30)[0]]
            for a in actions:
                obs, rew, te, tr, _ = vec.step(a)
                out += [obs, rew, te, tr]
            results.append(out)
        finally:
            vec.close()
    assert same(results[0], results[1])


# --- body9 ---------------------------------------------------------------------------------------


def test_body9_yaw_turns_and_forward_follows_the_heading():
    cfg = dataclasses.replace(EMPTY, action_set="body9")
    env = SAREnv(cfg)
    try:
        assert env.action_space.n == 9
        obs, info = env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (5.0, 0.0)})
        n = cfg.n_rays  # [lidar | distance | cos, sin of the bearing | previous action]
        assert (obs[n + 1], obs[n + 2]) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-6))
        turn = cfg.yaw_rate_dps * cfg.dt  # degrees per yaw action
        n_turns = round(90 / turn)
        for _ in range(n_turns):
            obs, _, _, _, info = env.step(BODY9_ACTIONS.index("yaw+"))
        np.testing.assert_allclose(info["position"], (0.0, 0.0, cfg.altitude_m))  # turning does not move
        yaw = math.radians(n_turns * turn)
        np.testing.assert_allclose(info["orientation"], (0, 0, math.sin(yaw / 2), math.cos(yaw / 2)), atol=1e-9)
        # the goal (east) is now to the right: bearing -yaw
        np.testing.assert_allclose(obs[n + 1:n + 3], (math.cos(-yaw), math.sin(-yaw)), atol=1e-6)
        _, _, _, _, info = env.step(BODY9_ACTIONS.index("forward"))
        step = cfg.step_length_m
        np.testing.assert_allclose(info["position"], (step * math.cos(yaw), step * math.sin(yaw), cfg.altitude_m),
                                   atol=1e-9)
        _, _, _, _, info = env.step(BODY9_ACTIONS.index("right"))  # right of north is east
        np.testing.assert_allclose(info["position"][:2], (step * math.cos(yaw) + step * math.sin(yaw),
                                                          step * math.sin(yaw) - step * math.cos(yaw)), atol=1e-9)
        for _ in range(n_turns):
            env.step(BODY9_ACTIONS.index("yaw-"))
        before = env.position
        _, _, _, _, info = env.step(BODY9_ACTIONS.index("forward"))
        np.testing.assert_allclose(info["position"] - before, (step, 0.0, 0.0), atol=1e-9)
        assert env.camera_yaw == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(info["orientation"], (0, 0, 0, 1), atol=1e-9)  # turned back: not a stale quaternion
    finally:
        env.close()


def test_the_proximity_penalty_reads_the_nearest_lidar_return(dense_env):
    env, cfg = dense_env, dense_env.config
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    fired = 0
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        nearest = float(env.lidar_ranges.min())
        assert env.lidar.nearest == nearest
        closeness = (cfg.proximity_threshold_m - nearest) / (cfg.proximity_threshold_m - cfg.drone_radius_m)
        expected = -cfg.proximity_penalty * min(max(closeness, 0.0), 1.0)
        assert info["reward_terms"]["proximity"] == pytest.approx(expected, abs=1e-12)
        fired += expected < 0
        if terminated or truncated:
            env.reset()
    assert fired > 10  # the arena is dense enough for the penalty to fire


# --- camera --------------------------------------------------------------------------------------


def test_camera_frame_is_a_plausible_image(dense_env):
    env = dense_env
    env.reset(seed=0)
    rgb = env.camera_frame().rgb
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
    assert rgb.reshape(-1, 3).std(axis=0).min() > 20  # not a blank frame
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 30  # flat-shaded, but many objects
    assert not magenta(rgb).any()  # no victim placed, nothing magenta


def test_horizontal_field_of_view_of_a_frame():
    # The coverage sector is as wide as what the camera sees: the pinhole's horizontal angle.
    def frame(vertical_fov_deg, width, height):
        return CameraFrame(rgb=np.zeros((height, width, 3), np.uint8), depth=np.zeros((height, width), np.float32),
                           view_matrix=(0.0,) * 16, projection_matrix=(0.0,) * 16, near=0.1, far=30.0,
                           position=(0.0, 0.0, 1.5), yaw=0.0, fov_deg=vertical_fov_deg)
    assert frame(60.0, 320, 240).hfov_deg == pytest.approx(75.18, abs=0.01)
    assert frame(90.0, 100, 100).hfov_deg == pytest.approx(90.0)


def test_victim_in_front_shows_magenta():
    env = SAREnv(EMPTY)
    try:
        env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (0.0, 5.0)})
        assert not magenta(env.camera_frame().rgb).any()
        env.reset(options={"world": scene(), "start": (0.0, 0.0), "goal": (0.0, 5.0), "victims": [(4.0, 0.5)]})
        frame = env.camera_frame()
        mask = magenta(frame.rgb)
        assert mask.sum() > 500
        cols = np.flatnonzero(mask.any(axis=0))
        assert cols.mean() < 160  # the victim stands a little left (+y) of the camera's axis (+x)
        rgb = frame.rgb.astype(int)
        assert (rgb[0] > 200).all() and (rgb[-1, :, 1] > rgb[-1, :, 0]).all()  # sky above, grass below
        env.reset(options={"goal": (0.0, 5.0)})  # a reset without victims removes them
        assert not magenta(env.camera_frame().rgb).any()
    finally:
        env.close()


def test_render_rgb_array_returns_the_camera_frame():
    env = gym.make(ENV_ID, config=EMPTY, render_mode="rgb_array")
    try:
        env.reset(options={"world": scene(POST), "start": (0.0, 0.0), "goal": (3.0, 0.0), "victims": [(4.0, 1.0)]})
        env_render_passive_checker(env)
        img = env.render()
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        np.testing.assert_array_equal(img, env.unwrapped.camera_frame().rgb)
        assert magenta(img).any()
    finally:
        env.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux's")
def test_human_mode_without_a_display_raises(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="display"):
        SAREnv(render_mode="human")
    with pytest.raises(ValueError, match="rgb"):
        SAREnv(render_mode="rgb")
