"""The PPO update: bit-identical to the replay-buffer loop it replaced; the authors' learner's returns and steps.

The artifact learner's committed results were trained with the replay-buffer
update kept below (`_reference_update`, a frozen copy). The fast update must give
the same losses, gradients, weights, Adam state and RNG stream bit for bit, on a
real batch from a real TorchRL collector in a real SAPIEN room.
"""

from __future__ import annotations

import os
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

os.environ["WANDB_MODE"] = "disabled"

from safenav.preset import get_preset  # noqa: E402
from safenav_recipes.learners import learner_overrides  # noqa: E402
from safenav_recipes.train import ConfigError, TrainConfig, parse_args  # noqa: E402
from safenav_recipes.utils_ppo import (  # noqa: E402
    ResumableEnv,
    make_loss,
    make_models,
    make_optimizer,
    mc_returns,
    ppo_update,
)

# -- the update as it was when the committed results were trained (frozen copy) --

def _reference_loss(actor, critic, cfg) -> tuple[GAE, ClipPPOLoss]:
    adv = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip,
                       entropy_coeff=cfg.entropy_coef, critic_coeff=cfg.value_coef,
                       loss_critic_type="l2", normalize_advantage=True)
    return adv, loss


def _reference_update(data: TensorDictBase, adv, loss_module, optim, buffer, cfg) -> dict[str, float]:
    keys = ("loss_objective", "loss_critic", "loss_entropy")
    if cfg.reward_scale != 1.0:
        data.set(("next", "reward"), data.get(("next", "reward")) * cfg.reward_scale)
    with torch.no_grad():
        data = adv(data)
    buffer.empty()
    buffer.extend(data.select("observation", "action", "action_log_prob", "advantage", "value_target",
                              "state_value").reshape(-1))
    params = [p for g in optim.param_groups for p in g["params"]]
    logged = (*keys, "kl_approx", "clip_fraction", "entropy")
    sums = torch.zeros(len(logged))
    n = 0
    for _ in range(cfg.epochs):
        for batch in buffer:
            out = loss_module(batch)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optim.zero_grad(set_to_none=True)
            total.backward()
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optim.step()
            sums += torch.stack([out[k].detach().float().mean() for k in logged])
            n += 1
    sums = (sums / n).tolist()
    return {k.replace("kl_approx", "kl"): v for k, v in zip(logged, sums, strict=True)}


# -- a real batch ---------------------------------------------------------------

def _batches(cfg: TrainConfig, room: str, n: int) -> list[TensorDictBase]:
    """`n` batches from a real collector, with the networks of a fresh seeded run."""
    torch.set_num_threads(cfg.threads)
    preset = get_preset(cfg.preset)
    torch.manual_seed(cfg.seed)
    _, _, actor, _ = make_models(preset.sensor.obs_size, preset.hidden_layers, preset.n_actions)
    env = ResumableEnv(room, cfg.num_envs, preset=preset, seed=cfg.seed, shortest_paths=False)
    collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=n * cfg.frames_per_batch,
                          auto_register_policy_transforms=False)
    out = [d.clone() for d in collector]
    collector.shutdown()
    return out


def _learner(cfg: TrainConfig, frozen: tuple[int, ...] = (), reference: bool = False):
    """Fresh seeded networks and their Adam (`reference`: built as when the committed results were trained)."""
    preset = get_preset(cfg.preset)
    torch.manual_seed(cfg.seed + 7)
    actor_net, critic_net, actor, critic = make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                       preset.n_actions)
    if reference:
        actor.module[-1].distribution_kwargs.pop("validate_args")  # torch's default: checked arguments
        optim = torch.optim.Adam([{"params": list(actor_net.parameters()), "lr": cfg.lr},
                                  {"params": list(critic_net.parameters()), "lr": cfg.critic_lr}], lr=cfg.lr)
        return actor_net, critic_net, actor, critic, optim
    return actor_net, critic_net, actor, critic, make_optimizer(actor_net, critic_net, frozen, cfg)


def _state(actor_net, critic_net, optim) -> dict[str, torch.Tensor]:
    """Weights, last gradients and Adam moments, flattened to one dict."""
    out = {}
    for tag, net in (("actor", actor_net), ("critic", critic_net)):
        for k, p in net.named_parameters():
            out[f"{tag}.{k}"] = p.detach().clone()
            out[f"{tag}.{k}.grad"] = p.grad.clone()
            for sk, sv in optim.state[p].items():
                out[f"{tag}.{k}.{sk}"] = sv.clone()
    return out


@pytest.fixture(scope="module")
def artifact_batches() -> list[TensorDictBase]:
    return _batches(TrainConfig(), "finalEnv", 2)


def test_artifact_update_is_bit_identical_to_the_replay_buffer_loop(artifact_batches):
    """Today's defaults, two consecutive updates: same losses, grads, weights, Adam state and RNG stream."""
    cfg = TrainConfig()
    results = []
    for fast in (False, True):
        actor_net, critic_net, actor, critic, optim = _learner(cfg, reference=not fast)
        torch.manual_seed(123)
        losses = []
        if fast:
            adv, loss = make_loss(actor, critic, cfg)
            for d in artifact_batches:
                losses.append(ppo_update(d.clone(), adv, loss, optim, cfg))
        else:
            adv, loss = _reference_loss(actor, critic, cfg)
            buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.frames_per_batch),
                                            sampler=SamplerWithoutReplacement(), batch_size=cfg.minibatch)
            for d in artifact_batches:
                losses.append(_reference_update(d.clone(), adv, loss, optim, buffer, cfg))
        results.append((losses, _state(actor_net, critic_net, optim), torch.get_rng_state()))
    (ref_losses, ref_state, ref_rng), (new_losses, new_state, new_rng) = results
    assert new_losses == ref_losses  # floats compared exactly
    assert ref_state.keys() == new_state.keys()
    different = [k for k in ref_state if not torch.equal(ref_state[k], new_state[k])]
    assert different == []
    assert torch.equal(ref_rng, new_rng)  # the next collection samples the same actions
    # and the update did something
    _, _, _, _, fresh = _learner(cfg)
    assert not torch.equal(next(iter(fresh.param_groups[0]["params"])), new_state["actor.0.weight"])


# -- the authors' learner -------------------------------------------------------

def test_mc_returns_restart_only_at_terminal_steps():
    # one row: reward 1 each step; terminal at t=2; t=4 a timeout (truncated, not terminal): no restart
    r = torch.ones(1, 6, 1)
    term = torch.tensor([[False, False, True, False, False, False]]).unsqueeze(-1)
    got = mc_returns(r, term, 0.5).squeeze()
    # backwards: t5 = 1; t4 = 1 + .5; t3 = 1 + .75; t2 terminal: 1; t1 = 1.5; t0 = 1.75
    assert got.tolist() == [1.75, 1.5, 1.0, 1.75, 1.5, 1.0]
    # rows are separate streams: no return crosses from one env's row into another's
    two = mc_returns(torch.tensor([[[0.0], [0.0]], [[5.0], [0.0]]]), torch.zeros(2, 2, 1, dtype=torch.bool), 0.9)
    assert two.squeeze(-1).tolist() == [[0.0, 0.0], [5.0, 0.0]]


def test_authors_update_matches_their_loss_by_hand():
    """Every epoch = one full-batch step on -min(rA, clip(r)A) + 0.5 MSE(V, R) - 0.01 H, R the normalised MC
    return, A = R - V(s) from the current critic, no clipping of gradients, one Adam with two groups."""
    base = replace(TrainConfig(), **learner_overrides("authors"))
    cfg = replace(base, num_envs=4, frames_per_batch=400, minibatch=400, epochs=3, preset="released")
    data = _batches(cfg, "finalEnv", 1)[0]
    runs = []
    for by_hand in (False, True):
        actor_net, critic_net, actor, critic, optim = _learner(cfg)
        assert [g["lr"] for g in optim.param_groups] == [3e-4, 1e-3]
        if not by_hand:
            adv, loss = make_loss(actor, critic, cfg)
            assert adv is None
            calls = {"actor": 0, "critic": 0}
            hooks = [net.register_forward_hook(lambda *_, k=k, c=calls: c.__setitem__(k, c[k] + 1))
                     for k, net in (("actor", actor_net), ("critic", critic_net))]
            ppo_update(data.clone(), adv, loss, optim, cfg)
            for h in hooks:
                h.remove()
            assert calls == {"actor": cfg.epochs, "critic": cfg.epochs}  # one forward of each net per epoch
        else:
            ret = mc_returns(data["next", "reward"], data["next", "terminated"], 0.99).reshape(-1)
            ret = (ret - ret.mean()) / (ret.std() + 1e-7)
            obs, act = data["observation"].reshape(-1, data["observation"].shape[-1]), data["action"].reshape(-1)
            old_lp = data["action_log_prob"].reshape(-1)
            for _ in range(cfg.epochs):
                dist = torch.distributions.Categorical(logits=actor_net(obs))
                v = critic_net(obs).squeeze(-1)
                a = ret - v.detach()
                ratio = torch.exp(dist.log_prob(act) - old_lp)
                surr = torch.min(ratio * a, torch.clamp(ratio, 0.8, 1.2) * a)
                total = (-surr).mean() + 0.5 * ((v - ret) ** 2).mean() - 0.01 * dist.entropy().mean()
                optim.zero_grad()
                total.backward()
                optim.step()
        runs.append([p.detach().clone() for p in [*actor_net.parameters(), *critic_net.parameters()]])
    for a, b in zip(*runs, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)  # same maths, another float order


def test_authors_learner_settings_and_cli():
    def config_from_args(argv: list[str]) -> TrainConfig:
        return parse_args(argv, prog="train", description="").train_config()

    cfg = config_from_args(["--out", "x", "--learner", "authors", "--num-envs", "1"])
    assert (cfg.learner, cfg.returns, cfg.epochs, cfg.minibatch, cfg.frames_per_batch) == ("authors", "mc", 80, 6000,
                                                                                            6000)
    assert (cfg.max_grad_norm, cfg.reward_scale, cfg.optimizer_scope, cfg.num_envs) == (0.0, 1.0, "run", 1)
    assert config_from_args(["--out", "x"]) == replace(TrainConfig(), out="x")
    assert config_from_args(["--learner=authors", "--out", "x", "--epochs", "5", "--freeze-critic", "true"]) == \
        replace(TrainConfig(), **{**learner_overrides("authors"), "epochs": 5, "freeze_critic": True, "out": "x"})
    with pytest.raises(ConfigError, match="unknown learner"):
        config_from_args(["--out", "x", "--learner", "mine"])
    with pytest.raises(ConfigError, match="returns must be one of"):
        replace(TrainConfig(), returns="td").validate()


def test_run_wide_adam_moves_frozen_weights_only_by_momentum():
    """optimizer_scope="run" (the authors'): frozen layers stay in the one Adam with zero gradients, so they drift
    a little after the freeze and then settle; "stage" (default) leaves their bits unchanged."""
    cfg = replace(replace(TrainConfig(), **learner_overrides("authors")), num_envs=4, frames_per_batch=400,
                  minibatch=400, epochs=30, preset="released")
    data = _batches(cfg, "finalEnv", 1)[0]
    drift = {}
    for scope in ("run", "stage"):
        c = replace(cfg, optimizer_scope=scope)
        actor_net, critic_net, actor, critic, optim = _learner(c)
        adv, loss = make_loss(actor, critic, c)
        ppo_update(data.clone(), adv, loss, optim, c)  # stage 0: nothing frozen
        optim = make_optimizer(actor_net, critic_net, (0,), c, previous=optim)
        before = actor_net[0].weight.detach().clone()
        ppo_update(data.clone(), adv, loss, optim, c)
        drift[scope] = (actor_net[0].weight - before).abs().max().item()
        assert not actor_net[0].weight.requires_grad
    assert drift["stage"] == 0.0
    assert drift["run"] > 0.0


# -- the authors' ToL and the per-stage critic freeze ------------------------------

def test_tol_authors_curriculum_and_unchanged_shipped_ones(tmp_path):
    from safenav_recipes.curriculum import CurriculumError, load_curriculum

    get = lambda m: load_curriculum(m, profile="paper", frames_per_batch=6000, n_hidden=2)  # noqa: E731
    tol_a = get("tol-authors")
    assert [(s.room, s.steps, s.freeze, s.freeze_critic) for s in tol_a.stages] == [
        ("baseEnv", 1_002_000, (), None), ("intEnv", 1_998_000, (), None), ("finalEnv", 3_000_000, (0, 1), False)]
    assert tol_a.as_dict()["stages"][2]["freeze_critic"] is False  # their loop breaks after the actor
    for m in ("e2e", "tol", "ft"):  # no new key: their config hashes stay those of the committed runs
        assert all(set(s) == {"room", "steps", "freeze"} for s in get(m).as_dict()["stages"])
    bad = tmp_path / "bad.toml"
    bad.write_text('[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = [0]\nfreeze_critic = "yes"\n')
    with pytest.raises(CurriculumError, match=r"bad.toml: stage 0 \(baseEnv\): 'freeze_critic' must be true or false"):
        get(str(bad))


def test_authors_learner_resumes_bit_exactly_across_a_stage_change(tmp_path):
    """The run-wide Adam is carried over the stage change, also when a run is killed there and resumed."""
    from safenav_recipes.checkpoint import load_checkpoint
    from safenav_recipes.train import train

    cur = tmp_path / "c.toml"
    cur.write_text('name = "c"\n[[stages]]\nroom = "baseEnv"\nsteps = 800\nfreeze = []\n'
                   '[[stages]]\nroom = "finalEnv"\nsteps = 800\nfreeze = [0, 1]\nfreeze_critic = true\n')
    cfg = replace(replace(TrainConfig(), **learner_overrides("authors")), method=str(cur), profile="paper",
                  preset="released", num_envs=4, frames_per_batch=400, minibatch=400, epochs=3, checkpoint_every=400)
    train(replace(cfg, out=str(tmp_path / "full")), quiet=True)
    assert train(replace(cfg, out=str(tmp_path / "cut")), quiet=True, stop_after=800) == {"stopped_at": 800}
    train(replace(cfg, out=str(tmp_path / "cut")), resume=True, quiet=True)
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    for net in ("actor", "critic"):
        assert all(torch.equal(a[net][k], b[net][k]) for k in a[net])
    # one Adam for the run: its step count runs on over both stages (2 + 2 updates x 3 epochs)
    assert {int(s["step"]) for s in a["optimizer"]["state"].values()} == {12}


@pytest.mark.parametrize("preset", ["paper", "released"])
def test_collection_policy_samples_what_the_probabilistic_actor_samples(artifact_batches, preset):
    from safenav_recipes.utils_ppo import collection_policy

    cfg = replace(TrainConfig(), preset=preset)
    actor_net, _, actor, _, _ = _learner(cfg)
    obs = artifact_batches[0]["observation"][:, :20].reshape(-1, artifact_batches[0]["observation"].shape[-1])
    for rows in (obs, obs[:4]):  # the artifact learner's 60 rooms and the authors' 4 (here 1200 and 4 rows)
        outs = []
        for policy in (actor, collection_policy(actor_net)):
            torch.manual_seed(5)
            with torch.no_grad():
                td = policy(TensorDict({"observation": rows}, [rows.shape[0]]))
            outs.append({k: td[k] for k in ("logits", "action", "action_log_prob")})
        assert all(torch.equal(outs[0][k], outs[1][k]) for k in outs[0])
        assert outs[1]["action"].shape == rows.shape[:1]
        if len(rows) > 4:
            assert outs[0]["action"].unique().numel() > 1  # a real draw, not a constant


def test_collection_policy_refuses_a_network_it_does_not_know():
    from safenav_recipes.utils_ppo import collection_policy

    with pytest.raises(TypeError, match="Linear, Tanh"):
        collection_policy(nn.Sequential(nn.Linear(53, 64), nn.ReLU(), nn.Linear(64, 6)))
