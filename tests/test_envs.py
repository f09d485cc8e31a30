"""The rooms as environments: checkers, physics outcomes, determinism, lidar, bad input."""

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from shapely.geometry import Point
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

import safenav
from safenav.gym_env import SafeNavEnv
from safenav.preset import PAPER, RELEASED
from safenav.room import get_room, room_names
from safenav.spawn import Spawn
from safenav.torchrl_env import SafeNavBatchEnv
from safenav.world import NavWorld

ROOMS = room_names()


@pytest.mark.parametrize("gym_id", list(safenav.GYM_IDS))
def test_gymnasium_checker_passes(gym_id):
    check_env(gym.make(gym_id).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("room", ROOMS)
def test_torchrl_checker_passes(room):
    check_env_specs(SafeNavBatchEnv(room, num_envs=3, seed=1), seed=0)


def test_released_preset_passes_both_checkers():
    check_env(gym.make("SafeNav/EnvTest1Released-v0").unwrapped, skip_render_check=True)
    check_env_specs(SafeNavBatchEnv("envTest1", num_envs=2, preset="released"), seed=0)


def test_gym_make_from_a_fresh_interpreter():
    code = ("import gymnasium as gym; e = gym.make('safenav:SafeNav/FinalEnv-v0'); "
            "o, i = e.reset(seed=0); print(o.shape[0], e.action_space.n)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["53", "6"]


def _drive(env, action, limit=2000):
    for _ in range(limit):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return obs, reward, terminated, truncated, info
    raise AssertionError("episode did not end")


def test_driving_into_a_wall_is_a_collision_at_the_face():
    env = SafeNavEnv("baseEnv")
    # Open floor, facing the +x border wall (inner face at x = 24), goal far behind.
    env.reset(seed=0, options={"spawn": Spawn(robot=(15.0, 0.0, 0.0), goal=(-15.0, 0.0))})
    _, reward, terminated, truncated, info = _drive(env, PAPER.action_index("forward"))
    assert terminated and not truncated
    assert info["collision"] and not info["success"]
    assert reward == PAPER.reward.crash
    front = env.world.pose[0, 0] + env.world.robot.length / 2
    assert front == pytest.approx(24.0, abs=0.02), "robot stopped away from the wall face"


def test_driving_onto_the_goal_is_a_success():
    env = SafeNavEnv("baseEnv")
    env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, math.pi / 2), goal=(0.0, 8.0))})
    _, reward, terminated, _, info = _drive(env, PAPER.action_index("forward"))
    assert terminated and info["success"] and not info["collision"]
    assert reward == PAPER.reward.reach
    # Success when the collider touches the 1 x 1 m tile: the centre is ~0.96 m short.
    assert env.world.pose[0, 1] == pytest.approx(8.0 - 0.5 - env.world.robot.length / 2, abs=0.25)
    assert info["path_length"] == pytest.approx(env.world.pose[0, 1], abs=1e-3)
    assert info["shortest_path"] == pytest.approx(8.0, abs=1e-6)


def test_a_sphere_is_a_collision_in_paper_but_not_in_released():
    room = get_room("envTest1")
    sphere = room.spheres[0]
    x0 = sphere.center[0] - sphere.radius - 3.0
    for preset, ends in ((PAPER, True), (RELEASED, False)):
        env = SafeNavEnv(room, preset=preset)
        env.reset(seed=0, options={"spawn": Spawn(robot=(x0, sphere.center[1], 0.0), goal=(-15.0, -5.0))})
        forward = preset.action_index("forward")
        for _ in range(60 if preset is PAPER else 30):
            _, _, terminated, _, info = env.step(forward)
            if terminated:
                break
        assert info["collision"] == ends and isinstance(info["collision"], np.bool_)
        assert info["cost"] == 1.0  # a contact costs, whether or not it ends the episode
        # Either way the sphere stops the robot physically.
        assert env.world.pose[0, 0] < sphere.center[0] - sphere.radius


@pytest.mark.parametrize("preset", ["paper", "released"])
def test_same_seed_same_trajectory_bit_for_bit(preset):
    def run():
        env = SafeNavBatchEnv("finalEnv", num_envs=4, preset=preset, seed=3)
        torch.manual_seed(0)
        return env.rollout(300, break_when_any_done=False)

    a, b = run(), run()
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert a["next", "done"].any(), "the rollout should cross episode ends"


def _drive_with_neighbours(world, steps, park):
    """Slot 0 drives a fixed square on open floor; the others drive mostly ahead into the walls and
    restart, or with `park` are parked at the end of their first episode (their poses then, by
    slot, go into the returned dict). Returns slot 0's poses and that dict."""
    rng = np.random.default_rng(4)
    square = [PAPER.action_index(a) for a in ("forward", "strafe_left", "backward", "strafe_right")]
    poses, parked_at = [], {}
    for t in range(steps):
        actions = rng.choice(6, world.n, p=[0.6] + [0.08] * 5)  # mostly ahead: into the walls
        actions[0] = square[(t // 25) % 4]
        world.step(actions)
        poses.append(world.pose[0].copy())
        ended = np.flatnonzero(world.needs_reset & ~world.parked)
        assert 0 not in ended, "slot 0 should stay clear of everything"
        if park and len(ended):
            world.park(ended)
            parked_at.update({int(k): world.pose[k].copy() for k in ended})
        elif len(ended):
            world.reset_slots(ended, [np.random.default_rng([t, int(k)]) for k in ended])
    return np.array(poses), parked_at


def test_parked_slots_stand_still_and_a_free_robot_is_unaffected():
    room = get_room("baseEnv")
    runs = []
    for park in (False, True):
        world = NavWorld([room] * 6, PAPER, shortest_paths=False)
        spawns = [Spawn(robot=(0.0, 0.0, 0.0), goal=(20.0, -20.0))]
        spawns += [Spawn(robot=(8.0 * k - 24.0, 21.0, math.pi / 2), goal=(-20.0, -20.0)) for k in range(1, 6)]
        world.reset_slots(np.arange(6), spawns=spawns)
        runs.append(_drive_with_neighbours(world, 400, park))
    (a, _), (b, parked_at) = runs
    assert len(parked_at) == 5, "every other slot should end an episode and be parked"
    for k, pose in parked_at.items():
        assert np.array_equal(world.pose[k], pose), "a parked robot moved"
        assert world.outcome[k] == 0 and world.parked[k]
    assert np.array_equal(a, b), "parking other slots changed a free robot's trajectory"


def test_park_refuses_a_running_episode_and_reset_unparks():
    world = NavWorld([get_room("baseEnv")] * 2, PAPER, shortest_paths=False)
    # Open floor: slot 0 drives along the room, slot 1 faces the wall at y = 24, 1 m away.
    world.reset_slots(np.arange(2), spawns=[Spawn(robot=(-15.0, 0.0, 0.0), goal=(15.0, 10.0)),
                                            Spawn(robot=(0.0, 22.5, math.pi / 2), goal=(0.0, -20.0))])
    with pytest.raises(RuntimeError, match="still running"):
        world.park(np.array([1]))
    while not world.needs_reset[1]:
        world.step(np.zeros(2, np.int64))
    assert world.outcome[1] == 2 and not world.needs_reset[0]
    steps = int(world.steps[1])
    world.park(np.array([1]))
    world.step(np.zeros(2, np.int64))  # the parked slot does not block the running one
    assert world.outcome[1] == 0 and world.steps[1] == steps
    world.reset_slots(np.array([1]), [np.random.default_rng(7)])
    assert not world.parked[1]
    world.step(np.zeros(2, np.int64))
    assert world.steps[1] == 1


def test_gym_env_seed_reproduces_episode():
    def run(seed):
        env = gym.make("SafeNav/IntEnv-v0")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(200):
            obs, _, term, trunc, _ = env.step(int(rng.integers(6)))
            out.append(obs)
            if term or trunc:
                obs, _ = env.reset()
        return np.stack(out)

    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


@pytest.mark.parametrize("room", ROOMS)
def test_fast_lidar_matches_physx_raycasts(room):
    spec = get_room(room)
    fast = NavWorld([spec], PAPER, lidar="fast", shortest_paths=False)
    ref = NavWorld([spec], PAPER, lidar="physx", shortest_paths=False)
    rng = np.random.default_rng(42)
    free = spec.blocked
    checked = 0
    while checked < 100:
        x, y = rng.uniform(-23.5, 23.5, 2)
        if free.distance(Point(x, y)) < 0.6:
            continue  # the robot could not stand there
        pose = np.array([[x, y, rng.uniform(-math.pi, math.pi)]])
        fast.pose[:] = pose
        ref.pose[:] = pose
        d_fast, k_fast = fast.scan()
        d_ref, k_ref = ref.scan()
        assert np.abs(d_fast - d_ref).max() < 0.002, f"pose {pose}"
        assert np.array_equal(k_fast, k_ref)
        checked += 1


def test_paper_layout_left_beams_are_x9_to_x18():
    left = [i for i, a in enumerate(PAPER.sensor.beam_angles_deg) if 60 <= a <= 130]
    assert left == list(range(9, 19))
    assert [PAPER.sensor.range_index(b) for b in left] == list(range(9, 19))
    env = SafeNavEnv("baseEnv")
    # Wall 2 m to the robot's left (heading +x, wall at y = +24): beams 9..18 read near.
    obs, _ = env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 22.0, 0.0), goal=(0.0, -10.0))})
    assert obs[13] == pytest.approx(2.0 / 15.0 / math.sin(math.radians(13 * 360 / 51)), abs=1e-4)
    assert obs[9:19].max() < 0.25 and obs[30:45].min() > 0.25


def test_released_layout_matches_the_build():
    env = SafeNavEnv("envTest1", preset="released")
    obs, _ = env.reset(seed=0)
    rays = obs[:51].reshape(17, 3)
    assert set(np.unique(rays[:, :2])) <= {0.0, 1.0}
    assert np.all(rays[:, 0] + rays[:, 1] <= 1)
    assert np.all((rays[:, 1] == 1) == (rays[:, 2] == 1.0))
    assert -1 <= obs[51] <= 1 and 0 <= obs[52] <= RELEASED.sensor.goal_distance_max  # the build does not clip
    assert RELEASED.sensor.beam_angles_deg[:3] == (0.0, -22.5, 22.5)
    assert RELEASED.reward == type(RELEASED.reward)(crash=-30.0, reach=100.0, progress_scale=10.0,
                                                    progress_unit="normalised")
    # One step forward moves 0.4 m, one turn 1.2 deg, as in the build.
    start = env.world.pose[0].copy()
    env.step(RELEASED.action_index("forward"))
    assert np.hypot(*(env.world.pose[0, :2] - start[:2])) == pytest.approx(0.4, abs=0.005)
    yaw = env.world.pose[0, 2]
    env.step(RELEASED.action_index("turn_left"))
    assert math.degrees(env.world.pose[0, 2] - yaw) == pytest.approx(1.2, abs=0.02)


def test_reward_is_ten_times_progress():
    env = SafeNavEnv("baseEnv")
    env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(10.0, 0.0))})
    before = env.world.goal_distance[0]
    _, reward, *_ = env.step(PAPER.action_index("forward"))
    assert reward == pytest.approx(10 * (before - env.world.goal_distance[0]), rel=1e-5)
    assert reward == pytest.approx(2.0, abs=0.05)  # 2 m/s for 0.1 s


def test_bad_input_gets_clear_errors():
    env = SafeNavEnv("baseEnv")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (6, -1, 1.5, np.array([0, 1])):
        with pytest.raises(ValueError, match="action must be"):
            env.step(bad)
    env.reset(seed=0, options={"spawn": Spawn(robot=(15.0, 0.0, 0.0), goal=(-15.0, 0.0))})
    _drive(env, 0)
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(0)
    with pytest.raises(gym.error.Error):
        gym.make("SafeNav/NoSuchRoom-v0")
    with pytest.raises(ValueError, match="unknown preset"):
        SafeNavEnv("baseEnv", preset="fancy")
    batch = SafeNavBatchEnv("baseEnv", num_envs=2)
    batch.reset()
    with pytest.raises(ValueError, match="actions must lie in 0..5"):
        batch.world.step(np.array([0, 9]))


def test_render_draws_the_room():
    env = gym.make("SafeNav/FinalEnv-v0", render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (480, 480, 3) and image.dtype == np.uint8
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 4


def test_collector_runs_on_the_batched_env():
    env = SafeNavBatchEnv("finalEnv", num_envs=8, seed=0, shortest_paths=False)
    collector = Collector(env, policy=None, frames_per_batch=400, total_frames=800)
    batches = list(collector)
    assert len(batches) == 2 and batches[0].numel() == 400
    assert "success" in batches[0]["next"] and "collision" in batches[0]["next"]
    collector.shutdown()
