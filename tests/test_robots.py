"""The robot's folder: its URDF and its constants agree, and the scene builds what they say."""

import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pytest
import sapien.physx as px

from safenav.preset import PAPER, PAPER_NORMALISED
from safenav.robots import RB_KAIROS
from safenav.room import get_room
from safenav.scene import RoomScene


def _chassis(urdf: str) -> tuple[np.ndarray, float]:
    """The size and z-offset of the chassis box, the URDF's only collision shape."""
    boxes = ET.fromstring(urdf).findall(".//collision")
    assert len(boxes) == 1
    size = np.array([float(v) for v in boxes[0].find("geometry/box").get("size").split()])
    z = float(boxes[0].find("origin").get("xyz").split()[2])
    return size, z


def test_urdf_is_package_data_of_the_robot_folder():
    urdf = RB_KAIROS.urdf_file()
    assert urdf.is_file()
    assert resources.files("safenav.robots.rb_kairos").joinpath("rb_kairos.urdf").read_text() == urdf.read_text()
    assert ET.fromstring(urdf.read_text()).get("name") == RB_KAIROS.name


def test_urdf_chassis_is_the_spec_collider_and_lies_below_the_lidar():
    size, z = _chassis(RB_KAIROS.urdf_file().read_text())
    # The URDF's box is length (along the heading, +x) x width x height.
    np.testing.assert_array_equal(size, [RB_KAIROS.length, RB_KAIROS.width, RB_KAIROS.height])
    # Beams start inside the robot's footprint; above the chassis they cannot hit the robot itself.
    assert z + RB_KAIROS.height / 2 < RB_KAIROS.lidar_height


def test_scene_builds_the_spec_robot():
    scene = RoomScene([get_room("baseEnv")] * 2, timestep=0.05, beam_range=RB_KAIROS.lidar_range)
    for slot in scene.slots:
        shapes = [s for link in slot.robot.get_links() for s in link.get_collision_shapes()]
        assert len(shapes) == 1 and isinstance(shapes[0], px.PhysxCollisionShapeBox)
        np.testing.assert_allclose(2 * shapes[0].half_size, [RB_KAIROS.length, RB_KAIROS.width, RB_KAIROS.height],
                                   rtol=1e-6)
        assert [j.damping for j in slot.joints] == [RB_KAIROS.drive_damping] * 3
        assert scene.slot_of_entity(slot.robot_body.entity) is None  # the robot is no obstacle


@pytest.mark.parametrize("preset", [PAPER, PAPER_NORMALISED], ids=lambda p: p.name)
def test_physical_presets_stay_under_the_top_speed(preset):
    # `released` is the build's teleport (0.4 m per 0.02 s step), not a physical speed.
    for a in preset.actions:
        assert np.hypot(a.forward, a.left) <= RB_KAIROS.top_speed
    assert preset.sensor.max_range == RB_KAIROS.lidar_range
