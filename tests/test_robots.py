"""Robots are data: each folder's URDF and robot.toml load and agree, the scene builds what they say, and a
second robot (compact_base) spawns, drives, collides and senses with its own collider and lidar."""

import copy
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import sapien.physx as px
from shapely.geometry import box

from safenav.lidar import physx_scan
from safenav.preset import DEFAULT_ROBOT, PAPER, PAPER_NORMALISED, RELEASED, get_preset
from safenav.robots import ROBOTS_DIR, RobotFileError, load_robot, robot_names
from safenav.room import RoomFileError, get_room, load_room, room_names
from safenav.scene import RoomScene
from safenav.spawn import Spawn, SpawnRule, draw_spawn, spawn_rule
from safenav.torchrl_env import SafeNavBatchEnv
from safenav.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, NavWorld

ROBOTS = robot_names()


def _chassis(urdf: str) -> tuple[np.ndarray, float]:
    """The size and z-offset of the chassis box, the URDF's only collision shape."""
    boxes = ET.fromstring(urdf).findall(".//collision")
    assert len(boxes) == 1
    size = np.array([float(v) for v in boxes[0].find("geometry/box").get("size").split()])
    z = float(boxes[0].find("origin").get("xyz").split()[2])
    return size, z


def test_two_robots_ship_and_the_presets_name_rb_kairos():
    assert {"rb_kairos", "compact_base"} <= set(ROBOTS)
    assert DEFAULT_ROBOT == "rb_kairos"
    for preset in (PAPER, PAPER_NORMALISED, RELEASED):
        assert preset.robot == load_robot("rb_kairos") and preset.sensor.max_range == 15.0


@pytest.mark.parametrize("name", ROBOTS)
def test_a_robot_folder_is_package_data_and_its_footprint_is_its_urdf_box(name):
    robot = load_robot(name)
    urdf = robot.urdf_file()
    assert urdf.is_file() and (ROBOTS_DIR / name / "robot.toml").is_file()
    assert ET.fromstring(urdf.read_text()).get("name") == robot.name == name
    size, z = _chassis(urdf.read_text())
    # The URDF's box is length (along the heading, +x) x width x height: the only place it is written.
    np.testing.assert_array_equal(size, [robot.length, robot.width, robot.height])
    assert robot.collider_z == z
    # Beams start inside the robot's footprint; above the chassis they cannot hit the robot itself.
    assert z + robot.height / 2 < robot.lidar_height
    assert robot.clearance >= robot.width / 2 - 1e-12
    assert load_robot(ROBOTS_DIR / name) is not robot and load_robot(ROBOTS_DIR / name).width == robot.width


@pytest.mark.parametrize("name", ROBOTS)
def test_scene_builds_the_spec_robot(name):
    robot = load_robot(name)
    scene = RoomScene([get_room("baseEnv")] * 2, timestep=0.05, beam_range=robot.lidar_range, robot=robot)
    for slot in scene.slots:
        shapes = [s for link in slot.robot.get_links() for s in link.get_collision_shapes()]
        assert len(shapes) == 1 and isinstance(shapes[0], px.PhysxCollisionShapeBox)
        np.testing.assert_allclose(2 * shapes[0].half_size, [robot.length, robot.width, robot.height], rtol=1e-6)
        assert [j.damping for j in slot.joints] == [robot.drive_damping] * 3
        assert scene.slot_of_entity(slot.robot_body.entity) is None  # the robot is no obstacle


@pytest.mark.parametrize("preset", [PAPER, PAPER_NORMALISED], ids=lambda p: p.name)
@pytest.mark.parametrize("name", ROBOTS)
def test_physical_presets_stay_under_each_robots_top_speed(preset, name):
    # `released` is the build's teleport (0.4 m per 0.02 s step), not a physical speed.
    on = preset.with_robot(name)
    for a in on.actions:
        assert np.hypot(a.forward, a.left) <= on.robot.top_speed
    assert on.sensor.max_range == on.robot.lidar_range
    assert get_preset(preset.name, robot=name) == on
    assert (on == preset) == (name == DEFAULT_ROBOT)


# -- the second robot in the rooms ---------------------------------------------


@pytest.mark.parametrize("room", room_names())
def test_the_compact_base_spawns_clear_in_every_room(room):
    spec, robot = get_room(room), load_robot("compact_base")
    rule = SpawnRule(spec, robot)
    # Its narrower body fits wherever the RB-Kairos fits (and, next to obstacles, in more cells).
    assert len(rule.robot_cells) >= len(SpawnRule(spec, load_robot("rb_kairos")).robot_cells)
    rng = np.random.default_rng(0)
    for _ in range(300):
        s = draw_spawn(spec, rng, robot)
        foot = robot.footprint(*s.robot)
        assert not spec.blocked.intersects(foot)
        gx, gy = spec.goal_size[0] / 2, spec.goal_size[1] / 2
        assert not foot.intersects(box(s.goal[0] - gx, s.goal[1] - gy, s.goal[0] + gx, s.goal[1] + gy))


def _drive(world, action, limit=2000):
    for _ in range(limit):
        world.step(np.array([action]))
        if world.needs_reset[0]:
            return
    raise AssertionError("episode did not end")


@pytest.mark.parametrize("name", ROBOTS)
def test_each_robot_collides_at_its_own_front_face(name):
    world = NavWorld([get_room("baseEnv")], PAPER, shortest_paths=False, robot=name)
    world.reset_slots(np.array([0]), spawns=[Spawn(robot=(15.0, 0.0, 0.0), goal=(-15.0, 0.0))])
    _drive(world, PAPER.action_index("forward"))
    assert world.outcome[0] == OUTCOME_COLLISION
    # The +x wall's inner face is at x = 24: the robot stopped with its own front on it.
    assert world.pose[0, 0] + world.robot.length / 2 == pytest.approx(24.0, abs=0.02)


@pytest.mark.parametrize("name", ROBOTS)
def test_each_robot_reaches_the_goal_with_its_own_footprint(name):
    world = NavWorld([get_room("baseEnv")], PAPER, robot=name)
    world.reset_slots(np.array([0]), spawns=[Spawn(robot=(0.0, 0.0, math.pi / 2), goal=(0.0, 8.0))])
    _drive(world, PAPER.action_index("forward"))
    assert world.outcome[0] == OUTCOME_SUCCESS
    # Success when its collider touches the 1 x 1 m tile: its centre half its length short of the tile's edge.
    assert world.pose[0, 1] == pytest.approx(8.0 - 0.5 - world.robot.length / 2, abs=0.25)
    assert world.path_length[0] == pytest.approx(world.pose[0, 1], abs=1e-3)
    assert world.shortest_path[0] == pytest.approx(8.0, abs=1e-6)


def test_the_lidar_sits_at_each_robots_own_height_and_reaches_its_own_range(tmp_path):
    """A 0.45 m low wall across an open room: the compact base's beams (0.35 m) meet it, the RB-Kairos's
    (0.58 m) pass over it; beyond its 10 m range the compact base reads nothing."""
    text = (Path(get_room("baseEnv").source).read_text()
            + '\n[[box]]\nname = "low wall"\ncenter = [5.0, 0.0]\nsize = [0.4, 30.0]\nheight = 0.45\n')
    (tmp_path / "low.toml").write_text(text)
    room = load_room(tmp_path / "low.toml")
    spawn = Spawn(robot=(0.0, 0.0, 0.0), goal=(-20.0, -20.0))
    reads = {}
    for name in ("rb_kairos", "compact_base"):
        world = NavWorld([room], PAPER, shortest_paths=False, robot=name)
        world.reset_slots(np.array([0]), spawns=[spawn])
        ahead = world.scan(np.array([0]))[0][0, 0]  # beam 0 points straight ahead, along +x
        slot = world.scene.slots[0]
        origin = slot.origin + np.array([0.0, 0.0, world.robot.lidar_height])
        world.scene.scene.step()  # PhysX sees the pose set by the reset after one step
        ref = physx_scan(world.scene.system, origin, 0.0, world.beam_angles[:1], world.preset.sensor.max_range)[0][0]
        assert ahead == pytest.approx(ref, abs=2e-3)  # the PhysX ray at the robot's own height agrees
        reads[name] = ahead
    assert reads["compact_base"] == pytest.approx(5.0 - 0.2, abs=1e-3)  # the low wall's near face
    assert reads["rb_kairos"] == 15.0  # over it: nothing within its 15 m (the border wall is 24 m away)
    world = NavWorld([get_room("baseEnv")], PAPER, shortest_paths=False, robot="compact_base")
    world.reset_slots(np.array([0]), spawns=[Spawn(robot=(-20.0, 0.0, 0.0), goal=(10.0, 10.0))])
    obs = world.observe(np.array([0]))[0]
    assert world.scan(np.array([0]))[0][0, 0] == 10.0 and obs[0] == 1.0  # 44 m of floor ahead: out of range


def test_a_robot_is_named_in_every_entry_point(tmp_path):
    folder = tmp_path / "mine"
    shutil.copytree(ROBOTS_DIR / "compact_base", folder)
    env = gym.make("SafeNav/EnvTest1-v0", robot="compact_base")
    assert env.unwrapped.world.robot.name == "compact_base" and env.observation_space.shape == (53,)
    obs, _ = env.reset(seed=0)
    copied = copy.deepcopy(env.unwrapped)  # a copy rebuilds the env on the same robot
    assert copied.world.robot == env.unwrapped.world.robot
    assert np.array_equal(copied.reset(seed=0)[0], obs)
    batch = SafeNavBatchEnv("finalEnv", num_envs=3, robot=folder)
    assert batch.world.robot.folder == str(folder.resolve()) and batch.preset.sensor.max_range == 10.0
    td = batch.rollout(5)
    assert td["next", "observation"].shape == (3, 5, 53)
    assert NavWorld([get_room("intEnv")], RELEASED, robot="compact_base").preset.sensor.max_range == 10.0


def test_a_room_too_tight_for_a_robot_is_refused_naming_room_and_robot(tmp_path):
    # One grid cell, 0.6 m from a box: the goal tile and the RB-Kairos fit, a 1.4 m wide robot does not.
    text = Path(get_room("baseEnv").source).read_text().replace("grid = [-20, 19]", "grid = [0, 0]")
    text += '\n[[box]]\nname = "near"\ncenter = [1.1, 0.0]\nsize = [1.0, 1.0]\nheight = 5.0\n'
    (tmp_path / "tight.toml").write_text(text)
    room = load_room(tmp_path / "tight.toml")
    NavWorld([room], PAPER)
    wide = _edited(tmp_path, spec=lambda s: s.replace('name = "compact_base"', 'name = "wide_base"'),
                   urdf=lambda u: u.replace('size="0.5 0.43 0.25"', 'size="0.5 1.4 0.25"'))
    with pytest.raises(RoomFileError, match=r"tight.toml: field spawn.grid: no grid cell where robot 'wide_base' "
                                            r"\(1.4 m wide\) fits"):
        NavWorld([room], PAPER, robot=wide)


# -- bad robot folders -----------------------------------------------------------


def _edited(tmp_path: Path, spec=None, urdf=None) -> Path:
    folder = tmp_path / "bot"
    shutil.copytree(ROBOTS_DIR / "compact_base", folder)
    if spec is not None:
        (folder / "robot.toml").write_text(spec((folder / "robot.toml").read_text()))
    if urdf is not None:
        (folder / "compact_base.urdf").write_text(urdf((folder / "compact_base.urdf").read_text()))
    return folder


@pytest.mark.parametrize("spec, urdf, message", [
    (lambda s: s.replace("height = 0.35", ""), None, r"robot.toml: missing field lidar.height"),
    (lambda s: s.replace("height = 0.35", "height = 0.2"), None, r"field lidar.height \(0.2 m\) must lie above the collider"),
    (lambda s: s.replace("range = 10.0", "range = -1.0"), None, r"field lidar.range must be a finite number > 0"),
    (lambda s: s.replace("top_speed = 2.0", 'top_speed = "fast"'), None, r"field drive.top_speed must be a finite number"),
    (lambda s: "wheels = 4\n" + s, None, r"unknown field \['wheels'\]"),
    (lambda s: s.replace("[drive]", "[drive]\ngear = 3"), None, r"unknown field \['drive.gear'\]"),
    (lambda s: s.replace('urdf = "compact_base.urdf"', 'urdf = "none.urdf"'), None, r"field urdf .*none.urdf.*: file not found"),
    (lambda s: s.replace('name = "compact_base"', 'name = ""'), None, r"field name must be a non-empty string"),
    (lambda s: s + "\n[lidar\n", None, r"robot.toml: not valid TOML"),
    (None, lambda u: u.replace('type="continuous"', 'type="revolute"'), r"joint 2 \('base_yaw'\) must be continuous"),
    (None, lambda u: u.replace("<collision>", "<visual><geometry><box size='1 1 1'/></geometry></visual><collision>"),
     r"has a <visual>"),
    (None, lambda u: u.replace('size="0.5 0.43 0.25"', 'size="0.5 0 0.25"'), r"chassis box size must be three positive"),
    (None, lambda u: u.replace('<origin xyz="0 0 0.145"/>\n      <geometry>', '<origin xyz="0.1 0 0.145"/>\n      <geometry>'),
     r"chassis box must sit on the base's centre"),
    (None, lambda u: u.replace("</robot>", ""), r"not valid XML"),
])
def test_a_bad_robot_folder_is_refused_naming_file_and_field(tmp_path, spec, urdf, message):
    folder = _edited(tmp_path, spec, urdf)
    with pytest.raises(RobotFileError, match=message):
        load_robot(folder)
    with pytest.raises(RobotFileError, match=message):  # every entry point reports the same
        SafeNavBatchEnv("baseEnv", num_envs=1, robot=str(folder))


def test_an_unknown_robot_lists_the_known_ones(tmp_path):
    with pytest.raises(RobotFileError, match=r"unknown robot 'r2d2'; known robots: \['compact_base', 'rb_kairos'\]"):
        NavWorld([get_room("baseEnv")], PAPER, robot="r2d2")
    with pytest.raises(RobotFileError, match=r"robot.toml: robot file not found"):
        load_robot(tmp_path)
    with pytest.raises(RobotFileError, match="unknown robot"):
        gym.make("SafeNav/BaseEnv-v0", robot="r2d2")


# -- the configurations and the realizable states name the robot -------------------------


def test_the_configs_robot_field_is_left_out_of_the_hash_by_default():
    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.evaluation import EvalConfig
    from safenav_recipes.run_dir import config_hash
    from safenav_recipes.train_config import TrainConfig

    cur = load_curriculum("tol", profile="quick", frames_per_batch=6000, n_hidden=3)
    default = config_hash(TrainConfig(), cur)
    # The hash of a default config as the code made it before the field existed.
    assert default == "f57c8ea4676770633c9cca89e16632d394cd1b3ee9109078a5aed41666814676"
    assert config_hash(TrainConfig(robot=None), cur) == default
    assert config_hash(TrainConfig(robot="compact_base"), cur) != default
    assert TrainConfig().robot is None and EvalConfig().robot is None


def test_realizable_states_are_free_for_the_robot_they_are_drawn_for():
    from safenav_recipes.verification.realizable import StateSampler

    rooms = ["envTest1", "envTest3"]
    small, big = StateSampler(rooms, PAPER, robot="compact_base"), StateSampler(rooms, PAPER)
    assert small.preset.sensor.max_range == 10.0 and big.robot.name == "rb_kairos"
    states, _ = small.draw(4000, np.random.default_rng(0))
    assert len(states.room) > 2000
    fits = [[spawn_rule(s.rooms[k], s.robot).robot_fits(*p) for k, p in zip(states.room, states.pose, strict=True)]
            for s in (small, big)]
    assert all(fits[0])  # every state is free for the compact base...
    assert not all(fits[1])  # ...and some, next to an obstacle, would not be for the RB-Kairos
    far = states.obs[:, :51] == 1.0  # a beam reads 1 where nothing lies within the robot's 10 m
    assert 0 < far.mean() < 1
