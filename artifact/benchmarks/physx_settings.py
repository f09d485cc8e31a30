"""What PhysX's own settings cost and what they change: `artifact bench env --physx-settings`.

Each variant builds the same worlds with one PhysX setting changed (none is adopted: the artifact's
world stays as it is) and plays the same episodes as the current world: every episode starts from
its own seeded spawn, and a trained policy acts greedily on what it senses, so an episode is a
function of its spawn and of the physics alone. Per variant: the cost of a world step and of
PhysX's steps inside it, per env step; and over the paired episodes, how many end the same way,
after the same number of steps, how far the robot's path length and its pose part from the current
world's (over the steps both episodes run), and the success and collision rates.

Variants:
- the robot articulation's solver position iterations, 4 and 1 (the world: SAPIEN's default 10);
- PGS instead of PhysX's TGS solver;
- contact offset 2 mm instead of SAPIEN's default 10 mm (shapes interact, and contacts are reported,
  from that far apart);
- the robot as one rigid body with its z translation and x, y rotations locked, its velocity set
  every physics step (the world: a 3-joint articulation tracking velocity targets).
SAPIEN 3.0.3 offers no choice of broad phase from Python; it is not varied.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

VARIANTS = ("current", "articulation-iterations-4", "articulation-iterations-1", "pgs-solver",
            "contact-offset-2mm", "rigid-body-locked-axes")


@contextlib.contextmanager
def _physx_config(variant: str) -> Iterator[None]:
    """SAPIEN's global configs for worlds built inside the block (new systems, bodies and shapes read them)."""
    import sapien.physx as px

    scene, shape = px.get_scene_config(), px.get_shape_config()
    try:
        if variant == "pgs-solver":
            changed = px.get_scene_config()
            changed.enable_tgs = False
            px.set_scene_config(changed)
        if variant == "contact-offset-2mm":
            changed = px.get_shape_config()
            changed.contact_offset = 0.002
            px.set_shape_config(changed)
        yield
    finally:
        px.set_scene_config(scene)
        px.set_shape_config(shape)


class _Joint:
    """One velocity target of a rigid-body robot, in the articulation joint's interface."""

    def __init__(self) -> None:
        self.target = 0.0

    def set_drive_velocity_target(self, v: float) -> None:
        self.target = float(v)

    def get_drive_velocity_target(self) -> np.ndarray:
        return np.array([self.target], np.float32)


class _RigidRobot:
    """A rigid box that moves in the plane, in the articulation's interface the world uses."""

    def __init__(self, body, origin: np.ndarray) -> None:
        self.body, self.origin = body, origin
        self.joints = [_Joint(), _Joint(), _Joint()]

    def get_links(self) -> list:
        return [self.body]

    def get_active_joints(self) -> list:
        return self.joints

    def set_qpos(self, q) -> None:
        import sapien

        x, y, yaw = (float(v) for v in q)
        self.body.entity.set_pose(sapien.Pose([self.origin[0] + x, self.origin[1] + y, self.origin[2]],
                                              [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))

    def get_qpos(self) -> np.ndarray:
        p = self.body.entity.pose
        w, _, _, z = p.q
        return np.array([p.p[0] - self.origin[0], p.p[1] - self.origin[1], 2 * np.arctan2(z, w)], np.float32)

    def set_qvel(self, v) -> None:
        self.body.set_linear_velocity([float(v[0]), float(v[1]), 0.0])
        self.body.set_angular_velocity([0.0, 0.0, float(v[2])])

    def get_qvel(self) -> np.ndarray:
        lv, av = self.body.linear_velocity, self.body.angular_velocity
        return np.array([lv[0], lv[1], av[2]], np.float32)

    def apply_targets(self) -> None:
        self.set_qvel([j.target for j in self.joints])


class _RigidStepper:
    """The scene's `step` for rigid-body robots: their velocities set to their targets before each physics step."""

    def __init__(self, scene, robots: list[_RigidRobot]) -> None:
        self._scene, self._robots = scene, robots

    def step(self) -> None:
        for r in self._robots:
            r.apply_targets()
        self._scene.step()

    def __getattr__(self, name):
        return getattr(self._scene, name)


def _rigid_world(rooms, preset):
    """A NavWorld whose robots are rigid boxes with locked axes (the robot's collider, the articulation's mass)."""
    import sapien
    import sapien.physx as px

    from safenav.scene import RoomScene
    from safenav.world import NavWorld

    class RigidScene(RoomScene):
        def _build_robot(self, k: int, origin: np.ndarray):
            robot = self.robot
            b = self.scene.create_actor_builder()
            b.add_box_collision(sapien.Pose([0, 0, robot.collider_z]),  # the URDF chassis's collider
                                half_size=[robot.length / 2, robot.width / 2, robot.height / 2])
            b.set_mass_and_inertia(12.0, sapien.Pose([0, 0, 0.254]), [0.5, 0.5, 0.8])
            b.set_initial_pose(sapien.Pose(origin))
            entity = b.build(name=f"slot{k}/{robot.name}")
            body = entity.find_component_by_type(px.PhysxRigidDynamicComponent)
            body.set_locked_motion_axes([False, False, True, True, True, False])
            body.set_disable_gravity(True)
            return _RigidRobot(body, origin)

    class RigidWorld(NavWorld):
        def _make_scene(self, rooms, timestep, beam_range):
            scene = RigidScene(rooms, timestep, beam_range, robot=self.robot)
            scene.scene = _RigidStepper(scene.scene, [s.robot for s in scene.slots])
            return scene

    return RigidWorld(rooms, preset, shortest_paths=False)


@dataclass
class _Episodes:
    """The paired episodes of one variant, in episode order."""

    outcome: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    path_length: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    world_s: float = 0.0
    physx_s: float = 0.0
    env_steps: int = 0


def _play(variant: str, room, preset, policy, episodes: int, num_envs: int, seed: int) -> _Episodes:
    """Play episodes 0..episodes-1 of `room` greedily in a world of `variant`; slots refill in episode order."""
    from safenav.spawn import draw_spawn
    from safenav.world import NavWorld

    from .env import _PhysXScene

    with _physx_config(variant):
        n = min(num_envs, episodes)
        world = _rigid_world([room] * n, preset) if variant == "rigid-body-locked-axes" else \
            NavWorld([room] * n, preset, shortest_paths=False)
    if variant.startswith("articulation-iterations-"):
        for s in world.scene.slots:
            s.robot.set_solver_position_iterations(int(variant.rsplit("-", 1)[1]))
    holder = world.scene.scene if isinstance(world.scene.scene, _RigidStepper) else world.scene
    if isinstance(holder, _RigidStepper):  # PhysX's steps alone, without the Python that sets the velocities
        holder._scene = _PhysXScene(holder._scene)
        physx = holder._scene.step
    else:
        holder.scene = _PhysXScene(holder.scene)
        physx = holder.scene.step
    out = _Episodes()
    rows: dict[int, int] = {}
    trail: dict[int, list] = {}
    record: dict[int, tuple] = {}

    def start(slots: np.ndarray, first: int) -> None:
        spawns = [draw_spawn(room, np.random.default_rng([seed, first + i])) for i in range(len(slots))]
        world.reset_slots(slots, spawns=spawns)
        world.observe(slots)
        for i, k in enumerate(slots.tolist()):
            rows[k] = first + i
            trail[first + i] = [world.pose[k, :2].copy()]

    start(np.arange(n), 0)
    next_episode = n
    while rows:
        actions = np.argmax(policy(world.obs), axis=1).astype(np.int64)
        t0 = time.thread_time()
        world.step(actions)
        out.world_s += time.thread_time() - t0
        out.env_steps += len(rows)
        for k, e in rows.items():
            trail[e].append(world.pose[k, :2].copy())
        ended = [k for k in rows if world.needs_reset[k]]
        for k in ended:
            e = rows.pop(k)
            record[e] = (int(world.outcome[k]), int(world.steps[k]), float(world.path_length[k]))
        fresh = np.array(ended[: max(0, episodes - next_episode)], np.int64)
        if len(fresh):
            start(fresh, next_episode)
            next_episode += len(fresh)
        rest = np.array(ended[len(fresh):], np.int64)
        if len(rest):
            world.park(rest)
    out.physx_s = physx.total
    for e in range(episodes):
        o, s, p = record[e]
        out.outcome.append(o)
        out.steps.append(s)
        out.path_length.append(p)
        out.poses.append(np.array(trail[e]))
    return out


def _compare(base: _Episodes, var: _Episodes) -> dict:
    from safenav.world import OUTCOME_COLLISION, OUTCOME_SUCCESS

    bo, vo = np.array(base.outcome), np.array(var.outcome)
    parted = []
    for a, b in zip(base.poses, var.poses, strict=True):
        m = min(len(a), len(b))
        parted.append(float(np.abs(a[:m] - b[:m]).max()))
    parted = np.array(parted)
    n = len(bo)
    return {
        "world_step_us": round(1e6 * var.world_s / var.env_steps, 2),
        "physx_step_us": round(1e6 * var.physx_s / var.env_steps, 2),
        "same_outcome": round(float((bo == vo).mean()), 4),
        "same_steps": round(float((np.array(base.steps) == np.array(var.steps)).mean()), 4),
        "path_length_abs_diff_m_mean": round(float(np.abs(np.array(base.path_length) - np.array(var.path_length)).mean()), 6),
        "pose_parted_m_median": float(np.median(parted)),
        "pose_parted_m_p90": float(np.quantile(parted, 0.9)),
        "success_rate": round(float((vo == OUTCOME_SUCCESS).mean()), 4),
        "collision_rate": round(float((vo == OUTCOME_COLLISION).mean()), 4),
        "success_minus_current_pp": round(100 * float((vo == OUTCOME_SUCCESS).mean() - (bo == OUTCOME_SUCCESS).mean()), 2),
        "episodes": n,
    }


def run(args: argparse.Namespace) -> dict:
    import tempfile
    from pathlib import Path

    import torch

    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav_recipes.evaluation.policies import check_policy, load_policy

    from .evaluate import _paper_checkpoint, _untrained_checkpoint

    torch.set_num_threads(1)
    preset = get_preset(args.preset)
    rooms = [get_room(r) for r in args.settings_rooms.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = args.checkpoint or _paper_checkpoint()
        name = str(ckpt) if ckpt else "untrained (seeded mlp)"
        source = check_policy(str(ckpt or _untrained_checkpoint(Path(tmp))))
        if source.preset != preset.name:
            preset = get_preset(source.preset)
        policy = load_policy(source)
        per_room: dict[str, dict] = {}
        repeat_identical = True
        for room in rooms:
            _play("current", room, preset, policy, min(16, args.episodes), args.num_envs, seed=0)  # compiles
            played = {v: _play(v, room, preset, policy, args.episodes, args.num_envs, seed=0) for v in VARIANTS}
            # The current world once more, last: its episodes must repeat to the bit, and its cost is the
            # mean of both runs, so that a drift of the host's speed does not favour the variants.
            again = _play("current", room, preset, policy, args.episodes, args.num_envs, seed=0)
            repeat_identical &= all(np.array_equal(a, b) for a, b in zip(played["current"].poses, again.poses,
                                                                          strict=True))
            played["current"].world_s = (played["current"].world_s + again.world_s) / 2
            played["current"].physx_s = (played["current"].physx_s + again.physx_s) / 2
            per_room[room.name] = {v: _compare(played["current"], played[v]) for v in VARIANTS}
    total = {}
    for v in VARIANTS:
        rows = [per_room[r][v] for r in per_room]
        total[v] = {k: rows[0][k] if len(rows) == 1 else round(float(np.mean([r[k] for r in rows])), 6)
                    for k in rows[0] if k != "episodes"}
        total[v]["episodes"] = sum(r["episodes"] for r in rows)
        total[v]["physx_saving_vs_current"] = round(1 - total[v]["physx_step_us"] / total["current"]["physx_step_us"], 3)
    return {"checkpoint": name, "preset": preset.name, "current_repeats_bit_for_bit": repeat_identical,
            "variants": total, "per_room": per_room}
