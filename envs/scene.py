"""SAPIEN scene holding N room slots side by side, each with its own robot.

One PhysX system steps all slots at once: a scene step costs about 50 us for 64
slots, far less than 64 separate scenes. Slots are laid out on a square grid far
enough apart that nothing in one slot can touch or be seen from another: see
`slot_spacing`. Builds on the CPU PhysX system only, since this machine has no
rendering device.
"""

from __future__ import annotations

import math
import operator
import warnings
from dataclasses import dataclass
from importlib import resources

import numpy as np

warnings.filterwarnings("ignore", module="sapien._vulkan_tricks")
import sapien  # noqa: E402
import sapien.physx as px  # noqa: E402

from .robots import RobotSpec  # noqa: E402
from .room import RoomSpec  # noqa: E402

# Smallest distance between slot origins, m. The shipped rooms (52 m outside, 15 m beams) need 67 m;
# every world whose rooms fit keeps exactly this spacing, so their slots sit where they always did.
SLOT_SPACING = 80.0


@dataclass
class Slot:
    """One room slot: where it sits in the scene, and its robot."""

    origin: np.ndarray
    robot: px.PhysxArticulation
    joints: list
    robot_body: object


class RoomScene:
    """A SAPIEN scene with one `robot` in each of N rooms."""

    def __init__(self, rooms: list[RoomSpec], timestep: float, beam_range: float, robot: RobotSpec):
        """`beam_range`: the longest lidar beam (m), which sets how far apart the slots must be."""
        self.robot = robot
        self.spacing = slot_spacing(rooms, beam_range)
        self.system = px.PhysxCpuSystem()
        self.scene = sapien.Scene([self.system])
        self.scene.set_timestep(timestep)
        self.slots: list[Slot] = []
        self._sphere_components: set = set()
        side = math.ceil(math.sqrt(len(rooms)))
        for k, room in enumerate(rooms):
            origin = np.array([(k % side) * self.spacing, (k // side) * self.spacing, 0.0])
            self._build_room(k, room, origin)
            robot = self._build_robot(k, origin)
            body = robot.get_links()[-1]
            self.slots.append(Slot(origin, robot, robot.get_active_joints(), body))
        self._slot_of_robot = {id(s.robot_body): k for k, s in enumerate(self.slots)}
        # Bound methods, looked up once: a world step makes one call per joint and slot, and the attribute
        # lookups cost as much as the calls. drive_setters[k * dof + j] sets joint j of slot k.
        self.dof = len(self.slots[0].joints)
        self.drive_setters = [j.set_drive_velocity_target for s in self.slots for j in s.joints]
        self.qpos_getters = [s.robot.get_qpos for s in self.slots]
        self.scene.step()  # let PhysX register the initial poses

    def joint_positions(self) -> np.ndarray:
        """Every robot's qpos as PhysX holds it, (N, dof) float32, in slot order."""
        return np.concatenate(list(map(operator.call, self.qpos_getters))).reshape(len(self.slots), self.dof)

    def _build_room(self, k: int, room: RoomSpec, origin: np.ndarray) -> None:
        builder = self.scene.create_actor_builder()
        for b in room.walls + room.boxes:
            pose = sapien.Pose(
                [origin[0] + b.center[0], origin[1] + b.center[1], b.height / 2],
                _quat_z(math.radians(b.yaw_deg)),
            )
            builder.add_box_collision(pose, half_size=[b.size[0] / 2, b.size[1] / 2, b.height / 2])
        builder.build_static(name=f"slot{k}/walls")
        for s in room.spheres:
            sb = self.scene.create_actor_builder()
            sb.add_sphere_collision(sapien.Pose([0, 0, 0]), radius=s.radius)
            sb.set_initial_pose(sapien.Pose([origin[0] + s.center[0], origin[1] + s.center[1], s.center[2]]))
            ent = sb.build_static(name=f"slot{k}/{s.name}")
            self._sphere_components.add(ent.find_component_by_type(px.PhysxRigidStaticComponent))

    def _build_robot(self, k: int, origin: np.ndarray) -> px.PhysxArticulation:
        spec = self.robot
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.name = f"slot{k}/{spec.name}"
        with resources.as_file(spec.urdf_file()) as urdf:
            robot = loader.load(str(urdf))
        robot.set_root_pose(sapien.Pose(origin))
        for j in robot.get_active_joints():
            j.set_drive_properties(stiffness=0.0, damping=spec.drive_damping, force_limit=spec.drive_force_limit)
            j.set_friction(spec.joint_friction)
        return robot

    def slot_of_entity(self, entity) -> int | None:
        """The slot of a room's static body (its walls, boxes or spheres); None for anything else."""
        name = entity.name
        if not name.startswith("slot") or name.endswith(f"/{self.robot.name}") or f"/{self.robot.name}/" in name:
            return None
        return int(name[4:].split("/", 1)[0])

    def is_sphere(self, component) -> bool:
        return component in self._sphere_components

    def contacts(self) -> list[tuple[int, bool]]:
        """(slot, touched_a_sphere) for every robot in contact with something now."""
        touching = []
        for c in self.system.get_contacts():
            a, b = c.bodies
            if id(a) in self._slot_of_robot:
                robot, other = a, b
            elif id(b) in self._slot_of_robot:
                robot, other = b, a
            else:
                continue
            # PhysX reports pairs up to 2 x contact offset apart with no impulse.
            if any(p.separation < 1e-3 for p in c.points):
                touching.append((self._slot_of_robot[id(robot)], other in self._sphere_components))
        return touching


def slot_spacing(rooms: list[RoomSpec], beam_range: float) -> float:
    """Distance between neighbouring slot origins (m) for a world of `rooms`.

    Each room is centred on its slot origin and nothing of it (walls, obstacles, a robot inside)
    reaches past its outer half-size h = max(interior) / 2 + wall thickness. Two neighbours are
    then at least spacing - 2 h_max apart, and a beam, which starts inside its own room and is at
    most `beam_range` long, cannot reach the other room when that gap is at least `beam_range`.
    Bodies are far further apart than PhysX's contact offset. The result is SLOT_SPACING unless
    a room needs more, then rounded up to a whole metre.
    """
    if not beam_range > 0 or not math.isfinite(beam_range):
        raise ValueError(f"beam_range must be a positive finite number of metres, got {beam_range!r}")
    half = max((max(r.interior) / 2 + r.wall_thickness for r in rooms), default=0.0)
    return max(SLOT_SPACING, float(math.ceil(2 * half + beam_range)))


def _quat_z(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
