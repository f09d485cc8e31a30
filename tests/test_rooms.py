"""Room files: geometry matches the authors' build; bad files are refused with the file and field named."""

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

from safenav.robots import load_robot
from safenav.room import RoomFileError, get_room, load_room, room_names
from safenav.spawn import draw_spawn

# From shared/reference/README.md (read out of the released Unity builds):
# obstacle footprint area (m2) and minimum gap (m); where obstacles touch, the
# gap between clusters of touching obstacles. In envTest2..5 some obstacles touch (as in envTest1), so
# the smallest gap is 0 and the reference's 0.025 m is the gap between clusters. The gaps are quoted to the
# centimetre (0.025 to the millimetre): GAP_TOL is half a centimetre.
REFERENCE = {
    "baseEnv": (50.0, 24.67, None),
    "intEnv": (173.3, 0.0, 7.23),
    "finalEnv": (181.4, 3.02, None),
    "envTest1": (268.7, 0.0, 3.97),
    "envTest2": (252.3, 0.0, 0.025),
    "envTest3": (248.9, 0.0, 0.025),
    "envTest4": (240.5, 0.0, 0.025),
    "envTest5": (249.1, 0.0, 0.025),
}
GAP_TOL = 0.005

GOOD = """
name = "tiny"
[walls]
interior = [10.0, 10.0]
thickness = 1.0
height = 2.0
[spawn]
grid = [-3, 3]
[goal]
size = [1.0, 1.0]
[[box]]
center = [0.0, 0.0]
size = [1.0, 2.0]
height = 1.0
"""


def test_eight_rooms_ship():
    assert room_names() == list(REFERENCE)


@pytest.mark.parametrize("name", list(REFERENCE))
def test_room_difficulty_matches_reference(name):
    room = get_room(name)
    area, gap, cluster_gap = REFERENCE[name]
    assert room.obstacle_area() == pytest.approx(area, abs=0.5)
    assert room.min_obstacle_gap() == pytest.approx(gap, abs=GAP_TOL)
    if cluster_gap is not None:
        assert room.min_cluster_gap() == pytest.approx(cluster_gap, abs=GAP_TOL)


def test_test_rooms_hold_two_spheres_and_no_inactive_box():
    for name in ("envTest1", "envTest5"):
        room = get_room(name)
        assert len(room.spheres) == 2 and len(room.boxes) == 13
        # The build's inactive 1 x 15 m box at y = 11 is left out.
        assert not any(abs(b.center[1] - 11.0) < 1e-6 and abs(b.center[0]) < 1e-6 for b in room.boxes)


def test_a_user_room_file_loads(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(GOOD)
    room = load_room(p)
    assert room.name == "tiny" and len(room.boxes) == 1
    assert room.obstacle_area() == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace("size = [1.0, 2.0]", "size = [1.0, -2.0]"), "box[0].size must be positive"),
        (lambda s: s.replace("size = [1.0, 2.0]\n", ""), "missing field box[0].size"),
        (lambda s: s.replace("thickness = 1.0\n", ""), "missing field walls.thickness"),
        (lambda s: s + "[[cylinder]]\ncenter = [1.0, 1.0]\n", "unknown field or shape ['cylinder']"),
        (lambda s: s.replace("center = [0.0, 0.0]", "center = [30.0, 0.0]"), "box[0] ('box 0') lies outside the room"),
        (lambda s: s.replace("size = [1.0, 2.0]", "size = [9.9, 9.9]"), "spawn.grid: no grid cell"),
        (lambda s: s.replace("interior = [10.0, 10.0]", "interior = [10.0]"), "walls.interior must be 2"),
        (lambda s: s + "[[box\n", "not valid TOML"),
    ],
)
def test_bad_room_files_are_refused_naming_file_and_field(tmp_path, edit, message):
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD))
    with pytest.raises(RoomFileError) as err:
        load_room(p)
    assert str(p) in str(err.value)
    assert message in str(err.value)


def test_unknown_room_lists_known_ones():
    with pytest.raises(RoomFileError, match="unknown room 'nope'.*finalEnv"):
        get_room("nope")
    with pytest.raises(RoomFileError, match="not found"):
        load_room(Path("/nonexistent/room.toml"))


@pytest.mark.parametrize("name", ["finalEnv", "envTest1"])
def test_ten_thousand_spawns_never_touch_an_obstacle(name):
    room = get_room(name)
    rng = np.random.default_rng(0)
    blocked = room.blocked
    for _ in range(10_000):
        s = draw_spawn(room, rng)
        foot = load_robot("rb_kairos").footprint(*s.robot)
        assert not foot.intersects(blocked)
        lo, hi = room.spawn_grid
        assert lo <= s.robot[0] <= hi and lo <= s.robot[1] <= hi
        assert room.goal_fits(*s.goal)
        gx, gy = s.goal
        assert not foot.intersects(box(gx - 0.5, gy - 0.5, gx + 0.5, gy + 0.5))
