"""The envs as Gymnasium, TorchRL and safe-RL code expects them: a cost, the step limit in the spec, numpy
info, the vector entry point, TorchRL's GymEnv and info readers, seeds and one-hot actions, video."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import TimeAwareObservation
from torchrl.envs import GymEnv, SerialEnv
from torchrl.envs.gym_like import default_info_dict_reader
from torchrl.envs.utils import check_env_specs

import safenav
from safenav.room import get_room
from safenav.spawn import Spawn
from safenav.torchrl_env import SafeNavBatchEnv, info_specs
from safenav.vector_env import SafeNavVectorEnv
from safenav.wrappers import SafetyGymnasiumStep

ROOT = Path(__file__).resolve().parents[1]
INFO_TYPES = {"success": np.bool_, "collision": np.bool_, "cost": np.float32, "path_length": np.float64,
              "shortest_path": np.float64, "goal_distance": np.float64}


def _at_a_sphere(preset_id: str):
    """An env whose robot faces a sphere of envTest1 3 m away, and the forward action."""
    room = get_room("envTest1")
    sphere = room.spheres[0]
    env = gym.make(preset_id)
    env.reset(seed=0, options={"spawn": Spawn(robot=(sphere.center[0] - sphere.radius - 3.0, sphere.center[1], 0.0),
                                              goal=(-15.0, -5.0))})
    return env, env.unwrapped.preset.action_index("forward")


# -- the cost --------------------------------------------------------------------------------------


def test_a_contact_costs_also_where_it_ends_nothing():
    env, forward = _at_a_sphere("SafeNav/EnvTest1Released-v0")
    costs, collisions = [], []
    for _ in range(40):
        _, _, terminated, _, info = env.step(forward)
        costs.append(info["cost"])
        collisions.append(info["collision"])
        assert not terminated  # in `released` a sphere stops the robot and ends nothing
    assert costs[0] == 0.0 and costs[-1] == 1.0 and not any(collisions)
    assert all(type(c) is np.float32 for c in costs)
    # the world's own record of the step agrees, and the batched env reports the same cost
    batch = SafeNavBatchEnv("envTest1", num_envs=1, preset="released", seed=0)
    td, got = batch.reset(), []
    batch.world.reset_slots(np.array([0]), spawns=[Spawn(robot=tuple(env.unwrapped.world.start[0]),
                                                         goal=tuple(env.unwrapped.world.goal[0]))])
    for _ in range(40):
        out = batch.step(td.set("action", torch.full((1,), forward)))
        got.append(out["next", "cost"].item())
        td = out["next"]
    assert got == [float(c) for c in costs]


def test_safety_gymnasium_step():
    env, forward = _at_a_sphere("SafeNav/EnvTest1-v0")  # in `paper` the sphere ends the episode
    safe = SafetyGymnasiumStep(env)
    for _ in range(60):
        obs, reward, cost, terminated, truncated, info = safe.step(forward)
        assert type(cost) is float and cost == info["cost"]
        if terminated:
            break
    assert terminated and info["collision"] and cost == 1.0 and reward == env.unwrapped.preset.reward.crash
    with pytest.raises(KeyError, match="info has no 'cost'"):
        e = SafetyGymnasiumStep(gym.make("CartPole-v1"))
        e.reset(seed=0)
        e.step(0)


def test_info_holds_numpy_scalars_of_fixed_types_and_no_done_key():
    env = gym.make("SafeNav/FinalEnv-v0")
    _, info = env.reset(seed=1)
    infos = [info]
    for a in np.random.default_rng(0).integers(6, size=30):
        *_, terminated, truncated, info = env.step(int(a))
        infos.append(info)
        if terminated or truncated:
            break
    for info in infos:
        assert {k: type(v) for k, v in info.items()} == INFO_TYPES
    assert not {"terminated", "truncated", "done"} & set(infos[0])


# -- the step limit --------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["paper", "paper-normalised", "released"])
def test_the_spec_holds_the_step_limit_in_force(preset):
    gid = safenav.gym_id("baseEnv", preset)
    limit = safenav.PRESETS[preset].max_steps
    assert gym.spec(gid).max_episode_steps == limit and gym.make(gid).spec.max_episode_steps == limit
    wrapped = TimeAwareObservation(gym.make(gid))  # refuses an env whose spec has no limit
    assert wrapped.observation_space.shape[0] == safenav.PRESETS[preset].sensor.obs_size + 1
    for n in (7, limit + 5):  # shorter and longer than the preset's own limit
        env = gym.make(gid, max_episode_steps=n)
        env.reset(seed=0, options={"spawn": Spawn(robot=(0.0, 0.0, 0.0), goal=(-20.0, 0.0))})
        turn = env.unwrapped.preset.action_index("turn_left")  # turning in place ends nothing
        ends = [env.step(turn)[3] for _ in range(n)]
        assert env.spec.max_episode_steps == n and ends == [False] * (n - 1) + [True]


def test_an_id_refuses_what_would_make_its_spec_wrong():
    with pytest.raises(ValueError, match=r"preset 'released' limits episodes to 1500 steps .* SafeNav/FinalEnvReleased-v0"):
        gym.make("SafeNav/FinalEnv-v0", preset="released")
    with pytest.raises(ValueError, match=r"pass max_episode_steps=20 to gym\.make"):
        gym.make("SafeNav/FinalEnv-v0", max_steps=20)
    gym.make("SafeNav/FinalEnv-v0", preset="paper-normalised")  # the same limit: the spec stays true


def test_an_id_without_the_package_prefix_names_its_fix():
    code = "import gymnasium as gym; gym.make('SafeNav/FinalEnv-v0')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode != 0 and "NamespaceNotFound" in out.stderr
    readme = (ROOT / "README.md").read_text()
    assert "NamespaceNotFound" in readme and "safenav:SafeNav/FinalEnv-v0" in readme


# -- the vector entry point --------------------------------------------------------------------------


def test_make_vec_builds_one_batched_world_with_the_vector_api():
    vec = gym.make_vec("SafeNav/BaseEnv-v0", num_envs=3, render_mode="rgb_array")
    assert isinstance(vec.unwrapped, SafeNavVectorEnv) and vec.num_envs == 3
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert vec.max_episode_steps == 1000 and vec.spec.id == "SafeNav/BaseEnv-v0"
    obs, info = vec.reset(seed=4)
    assert obs.shape == (3, 53) and vec.observation_space.contains(obs)
    assert {k: v.dtype.type for k, v in info.items() if not k.startswith("_")} == INFO_TYPES
    assert all(info[f"_{k}"].all() for k in INFO_TYPES)
    frames = vec.render()
    assert len(frames) == 3 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    with pytest.raises(ValueError, match="actions must be 3 integers"):
        vec.step(np.array([0, 1, 9]))
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.step(np.zeros(3, int))


@pytest.mark.parametrize("gid", ["SafeNav/FinalEnv-v0", "SafeNav/EnvTest3Released-v0"])
def test_the_vector_entry_point_gives_sync_vector_envs_episodes(gid):
    """Same seeds and actions, autoresets and truncations at a short limit: the same episodes. Env 0 sits at
    the scene's origin, as a lone env does, and matches bit for bit; the others sit at their slots' origins,
    so their lidar and poses round apart by float32 steps (about 1e-6), and their outcomes stay the same."""
    kw = {"num_envs": 4, "max_episode_steps": 60}
    fast = gym.make_vec(gid, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec(gid, vectorization_mode="sync", **kw)
    a, b = fast.reset(seed=11), sync.reset(seed=11)
    assert np.array_equal(a[0][0], b[0][0]) and np.allclose(a[0], b[0], rtol=0, atol=1e-5)
    ended = 0
    for t, act in enumerate(np.random.default_rng(3).integers(fast.single_action_space.n, size=(200, 4))):
        a, b = fast.step(act), sync.step(act)
        assert np.array_equal(a[0][0], b[0][0]) and a[1][0] == b[1][0], t
        assert np.allclose(a[0], b[0], rtol=0, atol=1e-4) and np.allclose(a[1], b[1], rtol=0, atol=1e-4), t
        assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3]), t  # terminated, truncated
        for k in INFO_TYPES:
            assert np.allclose(a[4][k].astype(np.float64), b[4][k].astype(np.float64), rtol=0, atol=1e-3), (k, t)
        ended += int(a[2].sum() + a[3].sum())
    assert ended >= 8  # collisions, successes and truncations at 60 steps happened and were reset


def test_torchrl_gym_env_over_the_ids_and_its_info_readers():
    vec = GymEnv("safenav:SafeNav/FinalEnv-v0", num_envs=4)
    check_env_specs(vec, seed=0)
    single = GymEnv("safenav:SafeNav/FinalEnv-v0")
    keys = ["success", "collision", "cost"]
    single.set_info_dict_reader(default_info_dict_reader(keys, spec=info_specs(keys)))
    check_env_specs(single, seed=0)
    td = single.rollout(30)
    assert td["next", "success"].dtype == torch.bool and td["next", "cost"].dtype == torch.float32
    lazy = GymEnv("safenav:SafeNav/FinalEnv-v0", num_envs=2)
    lazy.set_info_dict_reader(default_info_dict_reader())  # specs from the info's own dtypes
    check_env_specs(lazy, seed=0)
    td = lazy.rollout(10)
    assert td["next", "cost"].shape == (2, 10) and td["next", "collision"].dtype == torch.bool


# -- SafeNavBatchEnv ---------------------------------------------------------------------------------


def _starts(env) -> np.ndarray:
    env.reset()
    return env.world.start.copy()


def test_batch_env_seeds_fresh_unless_told_and_workers_get_their_own_streams():
    assert not np.array_equal(_starts(SafeNavBatchEnv("baseEnv", num_envs=4)),
                              _starts(SafeNavBatchEnv("baseEnv", num_envs=4)))
    seeded = SafeNavBatchEnv("baseEnv", num_envs=4, seed=5)
    assert np.array_equal(_starts(seeded), _starts(SafeNavBatchEnv("baseEnv", num_envs=4, seed=5)))
    seeded.set_seed(None)
    assert seeded.seed_in_force != 5
    serial = SerialEnv(2, lambda: SafeNavBatchEnv("baseEnv", num_envs=2, shortest_paths=False))
    serial.set_seed(3)
    first = serial.reset()["observation"]
    assert not torch.equal(first[0], first[1])  # each worker its own seed
    again = SerialEnv(2, lambda: SafeNavBatchEnv("baseEnv", num_envs=2, shortest_paths=False))
    again.set_seed(3)
    assert torch.equal(again.reset()["observation"], first)


def test_batch_env_one_hot_actions_and_device_and_the_gym_envs_keys():
    cat = SafeNavBatchEnv("finalEnv", num_envs=3, seed=2, device="cpu")
    hot = SafeNavBatchEnv("finalEnv", num_envs=3, seed=2, categorical_action_encoding=False)
    check_env_specs(hot, seed=0)
    assert hot.action_spec.shape == (3, 6) and cat.action_spec.shape == (3,)
    cat.set_seed(2)
    hot.set_seed(2)
    a, b = cat.reset(), hot.reset()
    for idx in np.random.default_rng(0).integers(6, size=(20, 3)):
        idx = torch.as_tensor(idx)
        a = cat.step(a.set("action", idx))["next"]
        b = hot.step(b.set("action", torch.nn.functional.one_hot(idx, 6).bool()))["next"]
        assert torch.equal(a["observation"], b["observation"]) and torch.equal(a["reward"], b["reward"])
        a, b = cat.reset(a.set("_reset", a["done"])) if a["done"].any() else a, \
            hot.reset(b.set("_reset", b["done"])) if b["done"].any() else b
    with pytest.raises(ValueError, match="one-hot action must hold one 1 per row"):
        hot.step(b.set("action", torch.ones(3, 6, dtype=torch.bool)))
    assert a.device == torch.device("cpu")
    keys = set(cat.observation_spec.keys()) - {"observation"}
    assert keys == set(INFO_TYPES)


# -- the cost consumed by a constrained update -------------------------------------------------------


def test_ppo_lagrangian_raises_its_multiplier_while_the_policy_collides():
    from safenav_recipes.ppo_lagrangian import LagrangianConfig, train_lagrangian
    from safenav_recipes.train_config import TrainConfig

    cfg = replace(TrainConfig(), num_envs=8, frames_per_batch=400, minibatch=200, epochs=2, seed=0, out="x")
    lag = LagrangianConfig(cost_limit=0.0, lambda_lr=50.0)
    log = train_lagrangian("finalEnv", cfg, lag, batches=3)
    assert [r["lambda"] for r in log][0] == 0.0
    for r in log:  # projected dual ascent on the batch's mean cost
        assert r["lambda_next"] == max(0.0, r["lambda"] + 50.0 * (r["mean_cost"] - 0.0))
        assert np.isfinite(r["loss_objective"])
    assert log[0]["mean_cost"] > 0 and log[-1]["lambda"] > 0  # untrained policies collide in finalEnv
    # the same first batch, penalised or not: the critic regresses other returns
    penalised = train_lagrangian("finalEnv", cfg, LagrangianConfig(lambda_init=10.0, lambda_lr=0.0), batches=1)
    free = train_lagrangian("finalEnv", cfg, LagrangianConfig(lambda_init=0.0, lambda_lr=0.0), batches=1)
    assert penalised[0]["mean_cost"] == free[0]["mean_cost"] == log[0]["mean_cost"]
    assert penalised[0]["mean_reward"] == free[0]["mean_reward"]
    assert penalised[0]["loss_critic"] != free[0]["loss_critic"] and free[0]["loss_critic"] == log[0]["loss_critic"]


# -- video and the README ---------------------------------------------------------------------------


def test_record_video_writes_an_episode(tmp_path):
    """Gymnasium's RecordVideo with its writer replaced: no moviepy needed (none is installed)."""
    from safenav.video import RecordVideo

    env = RecordVideo(gym.make("SafeNav/BaseEnv-v0", render_mode="rgb_array", max_episode_steps=15),
                                   str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(15):
        *_, terminated, truncated, _ = env.step(4)
        if terminated or truncated:
            break
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    import imageio.v2 as imageio

    frames = imageio.mimread(videos[0], format="FFMPEG")
    assert len(frames) == 16 and frames[0].shape[2] == 3  # the reset's frame and one per step


def test_the_readmes_first_example_runs_whole_episodes_and_prints_their_outcomes():
    block = re.search(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)[1]
    out = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().split("\n")
    assert len(lines) == 5 and all(line.startswith(f"episode {i}: ") for i, line in enumerate(lines)), out.stdout
    assert any("reached the goal" in line for line in lines), out.stdout  # the example shows a whole success
