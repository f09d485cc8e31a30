"""The world step against its plain reference: every drive target set, every robot read, numpy for the rest.

`NavWorld.step` sets only the joint targets that change, reads the robots in one pass and does its
bookkeeping in compiled loops; the lidar keeps each robot's beam directions while its heading holds.
None of that may change a bit. The reference below is the straightforward step (three drive calls
and one qpos read per robot, numpy arithmetic, the caster without kept directions), run on a twin
world with the same spawns and actions.
"""


from dataclasses import replace

import numpy as np
import pytest

from safenav.lidar import BeamDirections
from safenav.preset import get_preset
from safenav.room import get_room
from safenav.spawn import Spawn
from safenav.world import (
    OUTCOME_COLLISION,
    OUTCOME_NONE,
    OUTCOME_SUCCESS,
    OUTCOME_TIMEOUT,
    NavWorld,
    StepResult,
    _wrap,
)


class ReferenceWorld(NavWorld):
    """NavWorld with the plain step: what the world computed before it was made faster."""

    def step(self, actions: np.ndarray) -> StepResult:
        actions = np.asarray(actions)
        assert actions.min() >= 0 and actions.max() < len(self._twist)
        live = ~self.parked
        assert not (self.needs_reset & live).any()
        live_slots = np.flatnonzero(live)
        twist = self._twist[actions]
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        vx = (c * twist[:, 0] - s * twist[:, 1]).tolist()
        vy = (s * twist[:, 0] + c * twist[:, 1]).tolist()
        wz = twist[:, 2].tolist()
        slots = self.scene.slots
        for k in live_slots.tolist():
            jx, jy, jyaw = slots[k].joints
            jx.set_drive_velocity_target(vx[k])
            jy.set_drive_velocity_target(vy[k])
            jyaw.set_drive_velocity_target(wz[k])
        for _ in range(self.preset.physics_substeps):
            self.scene.scene.step()
        old_xy = self.pose[:, :2].copy()
        for k in live_slots.tolist():
            self.pose[k] = slots[k].robot.get_qpos()
        self.steps += live
        self.path_length += np.hypot(*(self.pose[:, :2] - old_xy).T)
        collision = np.zeros(self.n, bool)
        cost = np.zeros(self.n, np.float32)
        for k, sphere in self.scene.contacts():
            cost[k] = live[k]
            if not sphere or self.preset.spheres_end_episode:
                collision[k] = True
        collision &= live
        success = self._touches_goal() & ~collision & live
        old_distance = self.goal_distance
        self.goal_distance = np.hypot(*(self.goal - self.pose[:, :2]).T)
        r = self.preset.reward
        if r.progress_unit == "metre":
            reward = r.progress_scale * (old_distance - self.goal_distance)
        else:
            reward = r.progress_scale * ((old_distance - self.goal_distance) / self.preset.sensor.goal_distance_scale)
        reward = np.where(success, r.reach, np.where(collision, r.crash, reward))
        terminated = success | collision
        truncated = ~terminated & (self.steps >= self.preset.max_steps) & live
        self.outcome = np.where(success, OUTCOME_SUCCESS, np.where(
            collision, OUTCOME_COLLISION, np.where(truncated, OUTCOME_TIMEOUT, OUTCOME_NONE))).astype(np.int8)
        self.needs_reset |= terminated | truncated
        return StepResult(self.observe(live_slots).copy(), reward.astype(np.float32), terminated, truncated, cost)

    def _touches_goal(self) -> np.ndarray:
        d = self.goal - self.pose[:, :2]
        c, s = np.abs(np.cos(self.pose[:, 2])), np.abs(np.sin(self.pose[:, 2]))
        hl, hw = self._half_length, self._half_width
        gx, gy = self._goal_half[:, 0], self._goal_half[:, 1]
        sep_x = np.abs(d[:, 0]) > hl * c + hw * s + gx
        sep_y = np.abs(d[:, 1]) > hl * s + hw * c + gy
        cs, sn = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        du = np.abs(d[:, 0] * cs + d[:, 1] * sn)
        dv = np.abs(-d[:, 0] * sn + d[:, 1] * cs)
        sep_u = du > hl + gx * c + gy * s
        sep_v = dv > hw + gx * s + gy * c
        return ~(sep_x | sep_y | sep_u | sep_v)

    def scan(self, slots=None):
        slots = np.arange(self.n) if slots is None else np.asarray(slots, np.int64)
        return self.caster.cast(self.pose[slots], self.beam_angles, slots)  # no kept directions

    def _observation(self, slots):
        sensor = self.preset.sensor
        dist, kind = self.scan(slots)
        ranges = np.minimum(dist, sensor.max_range) / sensor.max_range
        m, nb = len(slots), sensor.n_beams
        obs = np.empty((m, sensor.obs_size), np.float32)
        if sensor.values_per_beam == 1:
            obs[:, :nb] = ranges
        else:
            block = obs[:, : 3 * nb].reshape(m, nb, 3)
            block[:, :, 0] = kind == 1
            block[:, :, 1] = kind == 0
            block[:, :, 2] = ranges
        delta = self.goal[slots] - self.pose[slots, :2]
        angle = np.degrees(_wrap(np.arctan2(delta[:, 1], delta[:, 0]) - self.pose[slots, 2]))
        distance = np.hypot(delta[:, 0], delta[:, 1])
        a = angle / 180.0
        obs[:, sensor.goal_angle_index] = (a + 1.0) / 2.0 if sensor.goal_angle_encoding == "unit" else a
        obs[:, sensor.goal_distance_index] = np.minimum(distance / sensor.goal_distance_scale, sensor.goal_distance_max)
        return obs


STATE = ("pose", "goal", "steps", "path_length", "goal_distance", "outcome", "needs_reset", "parked", "obs")


def _twins(rooms, preset, steps, seed, sticky, park_every=0, spawns=None, first=None, max_steps=None):
    """Step a NavWorld and a ReferenceWorld alike; assert every output and state equal at every step."""
    preset = get_preset(preset)
    preset = preset if max_steps is None else replace(preset, max_steps=max_steps)
    worlds = [cls([get_room(r) for r in rooms], preset, shortest_paths=False) for cls in (NavWorld, ReferenceWorld)]
    n = len(rooms)
    rngs = [[np.random.default_rng([seed, k]) for k in range(n)] for _ in worlds]
    for w, r in zip(worlds, rngs, strict=True):
        w.reset_slots(np.arange(n), r, spawns=spawns)
    actions = np.random.default_rng(seed + 100)
    prev = actions.integers(worlds[0].preset.n_actions, size=n) if first is None else np.full(n, first)
    ended = timeouts = 0
    for t in range(steps):
        a = np.where(actions.random(n) < sticky, prev, actions.integers(worlds[0].preset.n_actions, size=n))
        prev = a
        out = [w.step(a) for w in worlds]
        for f in ("obs", "reward", "terminated", "truncated", "cost"):
            assert np.array_equal(getattr(out[0], f), getattr(out[1], f)), f"{f} differs at step {t}"
        for k in STATE:
            assert np.array_equal(getattr(worlds[0], k), getattr(worlds[1], k)), f"{k} differs at step {t}"
        awake = [[not s.robot_body.sleeping for s in w.scene.slots] for w in worlds]
        assert awake[0] == awake[1], f"PhysX holds other robots awake at step {t}"
        done = np.flatnonzero(worlds[0].needs_reset & ~worlds[0].parked)
        ended += len(done)
        timeouts += int(out[0].truncated.sum())
        if park_every and t % park_every == 0 and len(done) > 1:
            for w in worlds:
                w.park(done[::2])
            done = done[1::2]
        for w, r in zip(worlds, rngs, strict=True):
            if len(done):
                w.reset_slots(done, [r[k] for k in done])
    drive = [np.array([[j.get_drive_velocity_target()[0] for j in s.joints] for s in w.scene.slots]) for w in worlds]
    assert np.array_equal(drive[0].view(np.int32), drive[1].view(np.int32)), "PhysX holds other drive targets"
    assert ended > 0, "the run should cross episode ends"
    return worlds, timeouts


def test_the_step_is_the_reference_step_with_random_actions_resets_and_parking():
    _twins(["finalEnv", "envTest1", "envTest3", "intEnv"] * 4, "paper", 1200, seed=0, sticky=0.0, park_every=9)


def test_robots_pushing_against_spheres_stay_awake_as_in_the_reference():
    """In `released` a sphere stops a robot without ending its episode: driving at it with one action
    for hundreds of steps sets the same targets again and again, which the step skips but for one
    call a robot (which wakes it). A robot that PhysX put to sleep would part from the reference."""
    room = get_room("envTest1")
    spawns = []
    for k in range(8):  # square on to a sphere, so that nothing turns the robot aside
        sphere = room.spheres[k % 2]
        spawns.append(Spawn(robot=(sphere.center[0] - sphere.radius - 1.0 - 0.2 * k, sphere.center[1], 0.0),
                            goal=(-20.0, -20.0)))
    forward = get_preset("released").action_index("forward")
    worlds, _ = _twins(["envTest1"] * 8, "released", 400, seed=1, sticky=0.997, spawns=spawns, first=forward)
    assert (worlds[0].steps > 300).any(), "some robot should have pushed at its sphere all along"


def test_normalised_reward_and_timeouts_match_the_reference():
    _, timeouts = _twins(["baseEnv", "envTest5"] * 3, "paper-normalised", 700, seed=2, sticky=0.7, max_steps=60)
    assert timeouts > 0


def test_kept_beam_directions_give_the_casts_bits():
    world = NavWorld([get_room("envTest2")] * 3, get_preset("paper"), shortest_paths=False)
    rng = np.random.default_rng(5)
    kept = BeamDirections(3, len(world.beam_angles))
    for _ in range(200):
        poses = np.column_stack([rng.uniform(-23, 23, 6), rng.uniform(-23, 23, 6),
                                 rng.choice([0.0, -0.0, 1.3, rng.uniform(-4, 4)], 6)])
        slots = rng.integers(3, size=6)
        a = world.caster.cast(poses, world.beam_angles, slots, kept)
        b = world.caster.cast(poses, world.beam_angles, slots)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    poses[:, 2] = np.nan  # never kept: a NaN heading computes its own (NaN) directions
    for _ in range(2):
        a, b = world.caster.cast(poses, world.beam_angles, slots, kept), world.caster.cast(poses, world.beam_angles, slots)
        assert np.array_equal(a[0], b[0], equal_nan=True) and np.array_equal(a[1], b[1])
    with pytest.raises(ValueError, match="beam directions kept for"):
        world.caster.cast(poses, world.beam_angles[:5], slots, kept)


def test_bench_env_prints_each_ratio_beside_its_limit():
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "safenav_artifact.cli", "bench", "env", "--num-envs", "4",
                          "--seconds", "0.4", "--json"], capture_output=True, text=True, timeout=300, check=True)
    r = json.loads(out.stdout)
    assert r["world_vs_physx_limit"] == 1.5 and r["env_vs_world_limit"] == 1.2
    # The world's step holds PhysX's and more; the env's holds the world's and more.
    assert r["world_step_us"] > r["physx_step_us"] + r["lidar_us"] > 0
    assert r["world_vs_physx"] > 1 and r["env_vs_world"] > 1
    assert r["world_vs_physx_met"] == (r["world_vs_physx"] <= 1.5)
    text = subprocess.run([sys.executable, "-m", "safenav_artifact.cli", "bench", "env", "--num-envs", "2",
                           "--seconds", "0.2"], capture_output=True, text=True, timeout=300, check=True).stdout
    assert "world_vs_physx_limit" in text and "env_vs_world " in text


def test_bench_env_physx_settings_plays_the_same_episodes_in_each_variant():
    import argparse

    from safenav_artifact.benchmarks import physx_settings

    args = argparse.Namespace(preset="paper", settings_rooms="baseEnv", episodes=6, num_envs=4, checkpoint=None)
    r = physx_settings.run(args)
    assert r["current_repeats_bit_for_bit"], "the current world must replay its episodes to the bit"
    assert set(r["variants"]) == set(physx_settings.VARIANTS)
    cur = r["variants"]["current"]
    assert cur["same_outcome"] == cur["same_steps"] == 1.0 and cur["pose_parted_m_p90"] == 0.0
    for v, row in r["variants"].items():
        assert row["episodes"] == 6 and row["physx_step_us"] > 0 and 0 <= row["same_outcome"] <= 1, v
    # Another solver or robot model moves the robots: some pose parts from the current world's.
    assert r["variants"]["rigid-body-locked-axes"]["pose_parted_m_p90"] > 0
