"""The world refuses what would make it silently wrong: rooms that reach into their neighbours' slots,
spawn grids outside the walls, bad arguments and actions; closed envs stay closed; copies rebuild."""

import copy
import dataclasses
import functools
import gc
import math
import pickle
import re
import weakref

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.collectors import Collector

import safenav
from safenav.gym_env import SafeNavEnv
from safenav.preset import DEFAULT_ROBOT, PAPER, PRESETS, RELEASED
from safenav.robots import load_robot
from safenav.room import RoomFileError, get_room, load_room, room_names
from safenav.scene import SLOT_SPACING, slot_spacing
from safenav.spawn import Spawn, draw_spawn, spawn_rule
from safenav.torchrl_env import SafeNavBatchEnv
from safenav.world import OUTCOME_COLLISION, NavWorld


def _room_file(tmp_path, name="user", interior=(48.0, 48.0), thickness=2.0, grid=(-20, 19), goal=(1.0, 1.0),
               boxes=((10.0, 10.0, 2.0),)):
    text = (f'name = "{name}"\n[walls]\ninterior = [{interior[0]}, {interior[1]}]\nthickness = {thickness}\n'
            f"height = 5.0\n[spawn]\ngrid = [{grid[0]}, {grid[1]}]\n[goal]\nsize = [{goal[0]}, {goal[1]}]\n")
    for x, y, side in boxes:
        text += f"[[box]]\ncenter = [{x}, {y}]\nsize = [{side}, {side}]\nheight = 2.0\n"
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


# -- slots never reach into each other ------------------------------------------------------------


@pytest.mark.parametrize("preset", [PAPER, RELEASED])
def test_shipped_rooms_keep_their_slot_origins(preset):
    # All eight rooms in one world, twice over (a 4 x 4 grid): origins on the 80 m grid as always.
    rooms = [get_room(name) for name in room_names()] * 2
    world = NavWorld(rooms, preset, shortest_paths=False)
    assert world.scene.spacing == SLOT_SPACING == 80.0
    expected = [[(k % 4) * 80.0, (k // 4) * 80.0, 0.0] for k in range(16)]
    assert [s.origin.tolist() for s in world.scene.slots] == expected


def test_slot_spacing_grows_only_for_rooms_that_need_it():
    base = get_room("baseEnv")
    assert slot_spacing([base] * 64, 15.0) == 80.0

    def outer(size):  # a room of outer size `size` (2 m walls)
        return dataclasses.replace(base, interior=(size - 4.0, size - 4.0))

    # 65 m outside + 15 m beams fit the old 80 m exactly; one more metre does not.
    assert slot_spacing([outer(65.0)], 15.0) == 80.0
    assert slot_spacing([outer(66.0)], 15.0) == 81.0
    assert slot_spacing([base, outer(154.0), base], 15.0) == 169.0
    assert slot_spacing([base], 40.0) == 92.0  # beams longer than the shipped 15 m widen the gap too
    with pytest.raises(ValueError, match="beam_range"):
        slot_spacing([base], float("nan"))


def _drive_ahead(room, n, heading, lidar):
    """Every slot's robot starts at the room's centre facing `heading` and drives forward into the
    wall. Returns poses (T, n, 3), observations (T + 1, n, obs) and the final world."""
    world = NavWorld([room] * n, PAPER, lidar=lidar, shortest_paths=False)
    spawn = Spawn(robot=(0.0, 0.0, heading), goal=(-60.0 * math.cos(heading), -60.0 * math.sin(heading)))
    world.reset_slots(np.arange(n), spawns=[spawn] * n)
    poses, obs = [], [world.observe().copy()]
    while not world.needs_reset.all():
        r = world.step(np.zeros(n, np.int64))
        poses.append(world.pose.copy())
        obs.append(r.obs)
    return np.array(poses), np.array(obs), world


@pytest.mark.parametrize("heading", [0.0, math.pi / 2])
def test_a_big_user_room_does_not_touch_its_neighbours(tmp_path, heading):
    # 150 m inside: with the old 80 m spacing the next slot's wall stood 3 m ahead of the robot.
    room = load_room(_room_file(tmp_path, "big", interior=(150.0, 150.0), grid=(-70, 70)))
    one_poses, one_obs, one = _drive_ahead(room, 1, heading, "physx")
    many_poses, many_obs, many = _drive_ahead(room, 4, heading, "physx")  # a 2 x 2 grid
    assert many.scene.spacing == 169.0
    assert one.outcome[0] == OUTCOME_COLLISION
    # The robot crossed its own room and stopped at its own far wall, 75 m out.
    reach = one_poses[-1, 0, 0] if heading == 0.0 else one_poses[-1, 0, 1]
    assert reach + one.robot.length / 2 == pytest.approx(75.0, abs=0.02)
    assert len(many_poses) == len(one_poses), "some slot's episode ended at another step"
    assert (many.outcome == OUTCOME_COLLISION).all()
    # Slot 0 shares the single slot's origin: the same bits. The others sit 169 m or more out, where
    # PhysX's float32 world coordinates round differently: poses agree to micrometres, PhysX beams to
    # well under a millimetre. A beam that met a neighbour's wall would read metres short.
    assert np.array_equal(many_poses[:, 0], one_poses[:, 0])
    assert np.array_equal(many_obs[:, 0], one_obs[:, 0])
    for k in range(1, 4):
        assert np.abs(many_poses[:, k] - one_poses[:, 0]).max() < 1e-4
        assert np.abs(many_obs[:, k] - one_obs[:, 0]).max() * PAPER.sensor.max_range < 1e-3, \
            "a beam saw another slot's room"


# -- spawn grids ----------------------------------------------------------------------------------


@pytest.mark.parametrize("interior, grid", [
    ((48.0, 48.0), (-30, 30)),   # far outside
    ((48.0, 48.0), (-20, 24)),   # ends on the wall face
    ((48.0, 20.0), (-20, 19)),   # fits along x, not along y
])
def test_a_spawn_grid_outside_the_walls_is_refused(tmp_path, interior, grid):
    path = _room_file(tmp_path, interior=interior, grid=grid, boxes=())
    with pytest.raises(RoomFileError, match=re.escape(str(path)) + r": field spawn\.grid .* outside the walls"):
        load_room(path)


def test_a_spawn_grid_up_to_the_walls_keeps_every_episode_inside(tmp_path):
    room = load_room(_room_file(tmp_path, grid=(-23, 23)))
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = draw_spawn(room, rng)
        assert max(abs(v) for v in (*s.robot[:2], *s.goal)) < 24.0
        assert spawn_rule(room, load_robot(DEFAULT_ROBOT)).robot_fits(*s.robot) and room.goal_fits(*s.goal)


def test_both_spawn_loops_raise_when_nothing_fits(tmp_path):
    # 0.8 m square: the robot's centre disc fits on cell (0, 0), its 0.93 m collider at no heading.
    tight = load_room(_room_file(tmp_path, "tight", interior=(0.8, 0.8), grid=(0, 0), goal=(0.5, 0.5), boxes=()))
    with pytest.raises(RoomFileError, match=r"tight\.toml: field spawn\.grid: no cell and heading .* 10000 draws"):
        draw_spawn(tight, np.random.default_rng(0))
    # 2 m square, one cell: the robot fits, but the only goal cell lies under it.
    one_cell = load_room(_room_file(tmp_path, "one_cell", interior=(2.0, 2.0), grid=(0, 0), boxes=()))
    with pytest.raises(RoomFileError, match=r"one_cell\.toml: field spawn\.grid: no goal cell clear of the robot"):
        SafeNavEnv(one_cell).reset(seed=0)


# -- arguments and actions ------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "10"])
def test_max_steps_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        SafeNavEnv("baseEnv", max_steps=bad)
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        SafeNavBatchEnv("baseEnv", num_envs=1, max_steps=bad)


def test_a_valid_max_steps_truncates_there():
    for env in (SafeNavEnv("baseEnv", max_steps=np.int64(3)), gym.make("SafeNav/BaseEnv-v0", max_episode_steps=3)):
        env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(-20.0, 0.0))})
        ends = [env.step(PAPER.action_index("turn_left"))[3] for _ in range(3)]
        assert ends == [False, False, True]


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_num_envs_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="num_envs must be a positive integer"):
        SafeNavBatchEnv("baseEnv", num_envs=bad)


def test_an_empty_room_list_is_refused():
    with pytest.raises(ValueError, match="rooms must hold at least one room"):
        SafeNavBatchEnv([])


@pytest.mark.parametrize("bad", [[1.7, 0.0], [float("nan"), 0.0], [float("inf"), 0.0], [6, 0], [-1, 0],
                                 [True, False]])
def test_torchrl_refuses_non_integer_nan_and_out_of_range_actions(bad):
    env = SafeNavBatchEnv("baseEnv", num_envs=2, seed=0, shortest_paths=False)
    td = env.reset()
    td["action"] = torch.tensor(bad)
    with pytest.raises(ValueError, match=re.escape("action must hold integers in 0..5")):
        env.step(td)


def test_torchrl_takes_whole_number_floats_as_their_index():
    runs = []
    for action in (torch.tensor([2, 0]), torch.tensor([2.0, 0.0]), torch.tensor([2.0, 0.0], dtype=torch.float64)):
        env = SafeNavBatchEnv("baseEnv", num_envs=2, seed=4, shortest_paths=False)
        td = env.reset()
        td["action"] = action
        runs.append(env.step(td)["next", "observation"])
    assert torch.equal(runs[0], runs[1]) and torch.equal(runs[0], runs[2])


@pytest.mark.parametrize("bad", [6, -1, float("nan"), np.float32("nan"), 1.7, np.array(float("nan"))])
def test_gymnasium_refuses_nan_like_an_out_of_range_action(bad):
    env = SafeNavEnv("baseEnv")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape("action must be an integer in 0..5")):
        env.step(bad)


# -- close ----------------------------------------------------------------------------------------


def test_a_closed_gymnasium_env_releases_its_scene_and_refuses_to_run():
    env = SafeNavEnv("baseEnv", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    scene = weakref.ref(env.world.scene)
    env.close()
    env.close()  # twice is harmless
    gc.collect()
    assert scene() is None, "the SAPIEN scene outlived close()"
    for call in (lambda: env.step(0), lambda: env.reset(seed=0), env.render):
        with pytest.raises(RuntimeError, match="SafeNavEnv is closed"):
            call()


def test_a_closed_torchrl_env_releases_its_scene_and_refuses_to_run():
    env = SafeNavBatchEnv("baseEnv", num_envs=2, seed=0, shortest_paths=False)
    td = env.reset()
    scene = weakref.ref(env.world.scene)
    env.close()
    gc.collect()
    assert scene() is None, "the SAPIEN scene outlived close()"
    with pytest.raises(RuntimeError, match="SafeNavBatchEnv is closed"):
        env.reset()
    td["action"] = torch.zeros(2, dtype=torch.int64)
    with pytest.raises(RuntimeError, match="SafeNavBatchEnv is closed"):
        env.step(td)


def test_a_collector_closes_its_env_when_its_frames_are_done():
    env = SafeNavBatchEnv("baseEnv", num_envs=2, seed=0, shortest_paths=False)
    collector = Collector(env, policy=None, frames_per_batch=20, total_frames=40)
    assert sum(batch.numel() for batch in collector) == 40
    collector.shutdown()
    with pytest.raises(RuntimeError, match="SafeNavBatchEnv is closed .*Collector"):
        env.rollout(3)


# -- copies ---------------------------------------------------------------------------------------


def _episode(env, steps=40, seed=None):
    obs, _ = env.reset(seed=seed)
    out, rng = [obs], np.random.default_rng(1)
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(6)))
        out.append(np.append(obs, [reward, info["path_length"], info["goal_distance"]]))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copy_rebuilds_the_env_and_continues_its_random_stream(tmp_path, how):
    path = _room_file(tmp_path, boxes=((5.0, 5.0, 3.0), (-8.0, 2.0, 2.0)))
    env = SafeNavEnv(str(path), preset="released", max_steps=30, render_mode="rgb_array")
    _episode(env, seed=3)
    path.unlink()  # the room travels as data: the copy needs no file
    clone = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    assert clone.world is not env.world and clone.world.scene is not env.world.scene
    assert clone.preset == env.preset and clone.preset.max_steps == 30 and clone.room == env.room
    assert clone.metadata["render_fps"] == 50 and clone.render_mode == "rgb_array"
    # Unseeded resets continue the same generator: the copy's next episodes are the original's.
    a, b = _episode(env) + _episode(env), _episode(clone) + _episode(clone)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_wrapped_env_pickles_with_its_spec():
    env = gym.make("SafeNav/IntEnv-v0", max_episode_steps=20)
    env.reset(seed=2)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.spec.id == "SafeNav/IntEnv-v0" and clone.unwrapped.spec == env.unwrapped.spec
    assert all(np.array_equal(x, y) for x, y in zip(_episode(env), _episode(clone), strict=True))


def test_async_vector_env_runs_pickled_copies():
    # "spawn" workers receive the env functions, and the envs they hold, only by pickling them.
    envs = [SafeNavEnv("finalEnv", max_steps=25), SafeNavEnv("envTest2", preset="paper", max_steps=25)]
    vec = gym.vector.AsyncVectorEnv([functools.partial(copy.deepcopy, e) for e in envs], context="spawn",
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    try:
        obs, _ = vec.reset(seed=[5, 6])
        actions = np.random.default_rng(0).integers(6, size=(25, 2))
        steps = [vec.step(a) for a in actions]
    finally:
        vec.close()
    for k, env in enumerate(envs):
        local_obs, _ = env.reset(seed=5 + k)
        assert np.array_equal(obs[k], local_obs)
        for a, (o, r, term, trunc, _) in zip(actions[:, k], steps, strict=True):
            lo, lr, lterm, ltrunc, _ = env.step(int(a))
            assert r[k] == np.float32(lr) and (term[k], trunc[k]) == (lterm, ltrunc)
            if lterm or ltrunc:
                break  # the vector env reset this slot at once
            assert np.array_equal(o[k], lo)


# -- the class docstring is the env's documentation -----------------------------------------------


def test_the_docstring_has_gymnasiums_sections():
    doc = SafeNavEnv.__doc__
    # Gymnasium's sections, and the per-step cost of safe RL beside the rewards.
    sections = ["Description", "Action Space", "Observation Space", "Rewards", "Cost", "Starting State",
                "Episode End", "Arguments", "Version History"]
    found = re.findall(r"^ *## (.+)$", doc, re.M)
    assert found == sections
    assert "{" not in doc.replace('{"spawn"', ""), "an unfilled placeholder"


@pytest.mark.parametrize("name", list(PRESETS))
def test_the_docstring_states_what_the_env_does(name):
    """Every number the docstring gives for a preset is measured on a real env of that preset."""
    doc = SafeNavEnv.__doc__
    env = SafeNavEnv("baseEnv", preset=name)
    p = env.preset
    assert env.metadata["render_fps"] == {"paper": 10, "released": 50}.get(name, round(1 / p.control_period))
    assert f"{env.metadata['render_fps']} for `{name}`" in doc
    assert gym.make(safenav.gym_id("baseEnv", name)).metadata["render_fps"] == env.metadata["render_fps"]
    # Rewards line: reach, crash, progress reward per metre and the step limit.
    m = re.search(rf"- `{name}`: reach (\S+), crash (\S+), progress = (\S+) per metre .* step limit (\d+) steps", doc)
    reach, crash, psi, limit = float(m[1]), float(m[2]), float(m[3]), int(m[4])
    assert limit == p.max_steps
    env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(15.0, 0.0))})
    before = env.world.goal_distance[0]
    _, reward, *_ = env.step(p.action_index("forward"))
    assert reward == pytest.approx(psi * (before - env.world.goal_distance[0]), rel=1e-4)
    env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(3.0, 0.0))})
    while not (out := env.step(p.action_index("forward")))[2]:
        pass
    assert out[4]["success"] and out[1] == reach
    env.reset(seed=0, options={"spawn": Spawn(robot=(20.0, 0.0, 0.0), goal=(-15.0, 0.0))})
    while not (out := env.step(p.action_index("forward")))[2]:
        pass
    assert out[4]["collision"] and out[1] == crash
    # Action table: one step of each action from rest moves the robot by the speeds times the period.
    table = doc[doc.index(f"`{name}` (control period"):]
    period = float(re.match(r"`\S+` \(control period (\S+) s", table)[1])
    assert period == p.control_period
    for i in range(p.n_actions):
        row = re.search(rf"^ *\| {i} \| (\w+) \| (\S+) \| (\S+) \| (\S+) \|$", table, re.M)
        assert row[1] == p.actions[i].name
        env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(-15.0, -15.0))})
        start = env.world.pose[0].copy()
        env.step(i)
        moved = env.world.pose[0] - start
        expected = np.array([float(row[2]), float(row[3]), math.radians(float(row[4]))]) * period
        assert np.abs(moved[:2] - expected[:2]).max() < 0.02 * max(1.0, abs(expected[:2]).max())
        assert moved[2] == pytest.approx(expected[2], abs=math.radians(0.05))
