"""The authors' learner's direct engine: the same data as TorchRL's collector, the same gradients as
ClipPPOLoss, the same draws as torch.multinomial; and the authors' checkpoint rule, resumed bit for bit.

Everything runs on real SAPIEN rooms and real collectors; nothing is mocked.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import set_skip_existing
from torchrl.collectors import Collector

os.environ["WANDB_MODE"] = "disabled"

from safenav.preset import get_preset  # noqa: E402
from safenav.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT  # noqa: E402
from safenav_recipes import fast_ppo as F  # noqa: E402
from safenav_recipes import utils_ppo as U  # noqa: E402
from safenav_recipes.checkpoint import load_checkpoint  # noqa: E402
from safenav_recipes.learners import learner_overrides  # noqa: E402
from safenav_recipes.train import ConfigError, TrainConfig, train  # noqa: E402
from safenav_recipes.train_logging import WINDOW, AuthorsRule  # noqa: E402

AUTHORS = replace(TrainConfig(), **learner_overrides("authors"), preset="released")
torch.set_num_threads(AUTHORS.threads)  # as training runs (more threads only spin on these small tensors)


def _nets(seed: int = 0, preset: str = "released"):
    p = get_preset(preset)
    torch.manual_seed(seed)
    return U.make_models(p.sensor.obs_size, p.hidden_layers, p.n_actions)


def _torchrl_batches(policy, seed: int, frames: int, n: int, preset: str = "released"):
    env = U.ResumableEnv("finalEnv", 4, preset=get_preset(preset), seed=seed, shortest_paths=False)
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=n * frames,
                          auto_register_policy_transforms=False)
    torch.manual_seed(11)
    out = [d.clone() for d in collector]
    collector.shutdown()
    return out, env


def _direct_batches(policy, seed: int, frames: int, n: int, preset: str = "released"):
    env = U.ResumableEnv("finalEnv", 4, preset=get_preset(preset), seed=seed, shortest_paths=False)
    collector = F.DirectCollector(env, policy, frames_per_batch=frames, total_frames=n * frames)
    torch.manual_seed(11)
    return list(collector), env


@pytest.fixture(scope="module")
def rollouts():
    """Three 1200-step batches of 4 finalEnv rooms with a fresh actor: TorchRL's and the direct collector's."""
    actor_net = _nets()[0]
    policy = U.collection_policy(actor_net)

    def torch_policy(obs):
        _, action, log_prob = policy.module(torch.from_numpy(obs))
        return action.numpy(), log_prob.numpy()

    with torch.no_grad():
        ref, ref_env = _torchrl_batches(policy, 3, 1200, 3)
        got, got_env = _direct_batches(torch_policy, 3, 1200, 3)
        fast, _ = _direct_batches(F.FastPolicy(actor_net), 3, 1200, 3)
    return {"ref": ref, "ref_env": ref_env, "got": got, "got_env": got_env, "fast": fast, "actor": actor_net}


def test_direct_collector_is_the_torchrl_collector_bit_for_bit(rollouts):
    """Fed the same policy, the plain loop returns TorchRL's batches bit for bit and logs the same actions."""
    ended = 0
    for d, r in zip(rollouts["ref"], rollouts["got"], strict=True):
        shape = d.shape
        pairs = {"observation": (d["observation"], r.observation), "action": (d["action"], r.action),
                 "log_prob": (d["action_log_prob"], r.log_prob)}
        for key, name in (("reward", "reward"), ("terminated", "terminated"), ("done", "done"),
                          ("success", "success"), ("collision", "collision")):
            pairs[key] = (d["next", name].reshape(shape), getattr(r, name))
        for key, (a, b) in pairs.items():
            assert a.numpy().dtype == b.dtype and np.array_equal(a.numpy(), b), key
        ended += int(r.done.sum())
    assert ended > 5  # episodes ended and were respawned inside the batches
    log_a, log_b = rollouts["ref_env"]._actions, rollouts["got_env"]._actions
    assert len(log_a) == len(log_b) == 900 and all(np.array_equal(a, b) for a, b in zip(log_a, log_b, strict=True))


def test_fast_policy_takes_the_same_draws_from_the_same_stream(rollouts):
    """The numpy policy's actions are the torch policy's (the same exponential variates, argmax(p / q)); its
    log-probabilities agree to float rounding."""
    for r, f in zip(rollouts["got"], rollouts["fast"], strict=True):
        assert np.array_equal(r.action, f.action)
        np.testing.assert_allclose(r.log_prob, f.log_prob, rtol=1e-5, atol=1e-6)
    # the draw itself, against torch.multinomial on the same float32 probabilities and generator state
    gen = torch.Generator().manual_seed(2)
    for trial in range(300):
        logits = (torch.randn(4, 6, generator=gen) * (0.1 + 8 * torch.rand(1, generator=gen))).numpy()
        z = logits.astype(np.float64)
        lse = np.log(np.exp(z - z.max(1, keepdims=True)).sum(1, keepdims=True)) + z.max(1, keepdims=True)
        probs = torch.from_numpy(np.exp(z - lse).astype(np.float32))
        torch.manual_seed(trial)
        want = torch.multinomial(probs, 1, True)[:, 0].numpy()
        after = torch.get_rng_state()
        torch.manual_seed(trial)
        action, log_prob = np.empty(4, np.int64), np.empty(4, np.float32)
        F._sample_rows(logits, torch.empty(4, 6).exponential_(1).numpy(), action, log_prob)
        assert np.array_equal(action, want) and torch.equal(after, torch.get_rng_state())
        np.testing.assert_array_equal(log_prob, (z - lse)[np.arange(4), action].astype(np.float32))


def test_mc_returns_are_the_torch_loop_bit_for_bit(rollouts):
    for d, r in zip(rollouts["ref"], rollouts["got"], strict=True):
        want = U.mc_returns(d["next", "reward"], d["next", "terminated"], 0.99).squeeze(-1).numpy()
        assert np.array_equal(F.mc_returns(r.reward, r.terminated, 0.99), want)


def test_fast_tanh_is_within_five_ulp():
    x = np.concatenate([np.linspace(-12, 12, 400_001), np.geomspace(1e-9, 1e-2, 20_001),
                        -np.geomspace(1e-9, 1e-2, 20_001), [0.0]]).astype(np.float32)
    y = torch.from_numpy(x.reshape(1, -1).copy())
    F.bias_tanh_(y)
    exact = np.tanh(x.astype(np.float64))
    ulp = np.abs(y.numpy()[0] - exact) / np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    assert ulp.max() <= 5 and ulp.mean() <= 1.5, (ulp.max(), ulp.mean())
    bias = torch.tensor([0.5, -2.0])
    t = torch.tensor([[0.25, 1.0], [-3.0, 9.0]])
    np.testing.assert_allclose(F.bias_tanh_(t.clone(), bias), torch.tanh(t + bias), rtol=0, atol=3e-7)
    with pytest.raises(TypeError, match="contiguous float32"):
        F.bias_tanh_(torch.zeros(4, 4).t())


def _clippppo_grads(actor_net, critic_net, actor, critic, optim, batch, cfg):
    """One gradient step's gradients as the TorchRL engine computes them (`utils_ppo._mc_update`'s epoch)."""
    _, loss = U.make_loss(actor, critic, cfg)
    flat = TensorDict({"observation": batch.observation, "action": batch.action,
                       "action_log_prob": batch.log_prob, "value_target": batch.returns[:, None]},
                      [len(batch.action)])
    v = critic_net(batch.observation)
    flat.set("state_value", v)
    flat.set("advantage", batch.returns[:, None] - v.detach())
    with set_skip_existing(True):
        out = loss(flat)
    optim.zero_grad(set_to_none=False)
    (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]).backward()
    return [float(out[k].detach().float().mean()) for k in U.LOGGED]


def _batch(rollout, cfg) -> F.Batch:
    ret = torch.from_numpy(F.mc_returns(rollout.reward, rollout.terminated, cfg.gamma)).reshape(-1)
    ret = (ret - ret.mean()) / (ret.std() + 1e-7)
    obs = rollout.observation
    return F.Batch(torch.from_numpy(obs.reshape(-1, obs.shape[-1])), torch.from_numpy(rollout.action.reshape(-1)),
                   torch.from_numpy(rollout.log_prob.reshape(-1)), ret)


@pytest.mark.parametrize("frozen", [(), (0, 1)])
def test_hand_written_gradients_are_clipppoloss_autograd_gradients(rollouts, frozen):
    """Every parameter's gradient and every logged quantity of one step, against autograd through ClipPPOLoss;
    frozen layers (the authors' ToL in finalEnv: both networks) keep their zero gradients in both."""
    cfg = AUTHORS
    batch = _batch(rollouts["got"][0], cfg)
    grads = []
    for engine in ("torchrl", "direct"):
        actor_net, critic_net, actor, critic = _nets(5)
        optim = U.make_optimizer(actor_net, critic_net, (), cfg, fused=engine == "direct")
        for p in [*actor_net.parameters(), *critic_net.parameters()]:
            p.grad = torch.full_like(p, 7.0)  # gradients of an earlier stage: zeroed, never left over
        U.make_optimizer(actor_net, critic_net, frozen, cfg, freeze_critic=True, previous=optim)
        if engine == "torchrl":
            logged = _clippppo_grads(actor_net, critic_net, actor, critic, optim, batch, cfg)
        else:
            update = F.MCUpdate(actor_net, critic_net, optim, cfg)
            update._workspace(len(batch.action))
            update._forward(batch.observation)
            sums = np.zeros(5)
            F._ppo_rows(update.out[0].numpy(), update.out[1].numpy(), batch.action.numpy(),
                        batch.log_prob.double().numpy(), batch.returns.double().numpy(), update.lo, update.hi,
                        cfg.entropy_coef, cfg.value_coef, update.d_out[0].numpy(), update.d_out[1].numpy(), sums)
            update._backward(batch.observation)
            n = len(batch.action)
            logged = [sums[0] / n, cfg.value_coef * sums[1] / n, -cfg.entropy_coef * sums[2] / n, sums[3] / n,
                      sums[4] / n, sums[2] / n]
        grads.append(([p.grad.clone() for p in [*actor_net.parameters(), *critic_net.parameters()]], logged))
    (ref, ref_logged), (got, got_logged) = grads
    for a, b in zip(ref, got, strict=True):
        if not a.any():
            assert not b.any()  # frozen: zero in both
        else:
            assert float((a - b).norm() / a.norm()) < 1e-5
    assert sum(not g.any() for g in ref) == (8 if frozen else 0)  # 2 layers x (weight, bias) x 2 networks
    np.testing.assert_allclose(got_logged, ref_logged, rtol=1e-5, atol=1e-6)


def test_direct_update_follows_the_torchrl_update_over_many_steps(rollouts):
    """30 full-batch steps of each engine from the same networks: the same run up to float rounding."""
    cfg = replace(AUTHORS, epochs=30)
    data = rollouts["ref"][0]
    out = {}
    for engine in ("torchrl", "direct"):
        c = replace(cfg, engine=engine)
        actor_net, critic_net, actor, critic = _nets(5)
        optim = U.make_optimizer(actor_net, critic_net, (), c, fused=engine == "direct")
        if engine == "torchrl":
            adv, loss = U.make_loss(actor, critic, c)
            logged = U.ppo_update(data.clone(), adv, loss, optim, c)
        else:
            logged = F.direct_update(rollouts["got"][0], F.MCUpdate(actor_net, critic_net, optim, c), optim, c)
        out[engine] = ([p.detach().clone() for p in [*actor_net.parameters(), *critic_net.parameters()]], logged)
    for a, b in zip(out["torchrl"][0], out["direct"][0], strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=2e-6)
    assert out["torchrl"][1].keys() == out["direct"][1].keys()
    for k, v in out["torchrl"][1].items():
        assert out["direct"][1][k] == pytest.approx(v, rel=1e-3, abs=1e-5), k


def test_direct_engine_settings():
    assert (AUTHORS.engine, AUTHORS.rule_success_e2e, AUTHORS.rule_success_curriculum) == ("direct", 0.70, 0.75)
    assert (TrainConfig().engine, TrainConfig().rule_success_e2e) == ("torchrl", None)
    with pytest.raises(ConfigError, match="engine 'direct' runs the authors' update"):
        replace(TrainConfig(), engine="direct")
    with pytest.raises(ConfigError, match="engine must be one of"):
        replace(AUTHORS, engine="fast")
    with pytest.raises(ConfigError, match=r"rule_success_e2e must be a number in \[0, 1\] or None"):
        replace(AUTHORS, rule_success_e2e=1.5)
    with pytest.raises(ConfigError, match="rule_success_curriculum must be"):
        replace(AUTHORS, rule_success_curriculum="high")


def test_the_committed_artifact_runs_keep_their_config_hash():
    """The new fields at their artifact defaults stay out of the hash: committed runs are still current."""
    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.run_dir import config_hash

    runs = sorted(Path("results/quick/runs").glob("*/config.json"))
    assert runs
    for path in runs:
        saved = json.loads(path.read_text())
        cfg = TrainConfig(**{k: saved[k] for k in saved if k in TrainConfig.__dataclass_fields__})
        cur = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                              n_hidden=len(get_preset(cfg.preset).hidden_layers))
        assert config_hash(cfg, cur) == saved["config_hash"], path


# -- the authors' checkpoint rule ---------------------------------------------------

def test_authors_rule_checks_every_100_episodes_on_ended_ones():
    """Checks after episodes 1, 101, 201, ...; timeouts count as episodes but never enter the window; the
    share is over 100 even when fewer have ended; a save needs >= threshold and >= the best saved."""
    rule = AuthorsRule(0.70)
    s, c, t = OUTCOME_SUCCESS, OUTCOME_COLLISION, OUTCOME_TIMEOUT
    assert rule.observe([s]) is None and rule.checks == 1  # episode 1: 1/100
    assert rule.observe([s] * 69 + [t] * 30) is None  # episodes 2..100: no check
    assert rule.observe([s]) == (101, 0.71) and rule.best == 0.71  # 71 successes; the 30 timeouts left out
    assert rule.observe([c] * 99) is None
    assert rule.observe([s]) is None  # episode 201: the window's last 100 ended: 28 goals, 72 crashes
    assert (rule.checks, rule.fired, rule.episodes) == (3, 1, 201)
    rule2 = AuthorsRule(0.0)
    assert rule2.observe([c]) == (1, 0.0)  # 0 >= 0 and >= the best (0): saves
    assert rule2.observe([c] * 100) == (101, 0.0)  # ties with the best save again: the last save wins
    assert len(AuthorsRule(0.5).window) == 0 and WINDOW == 100


def _rule_run_config(tmp_path: Path) -> TrainConfig:
    cur = tmp_path / "rule.toml"
    cur.write_text('name = "rule"\n[[stages]]\nroom = "finalEnv"\nsteps = 100000\nfreeze = []\n')
    # The authors' learner on more rooms and fewer epochs, to end a few hundred episodes in seconds; at 0 the rule
    # saves whenever the success is back at its best.
    return replace(AUTHORS, method=str(cur), profile="paper", num_envs=20, frames_per_batch=2000, minibatch=2000,
                   epochs=2, checkpoint_every=20000, rule_success_e2e=0.0)


def test_authors_rule_resumes_bit_for_bit_after_a_kill(tmp_path):
    """A real short training stopped at a checkpoint and resumed: the rule's state, its file and the run's
    summary equal the uninterrupted run's; a stale rule file left by the kill is put back as the checkpoint
    knew it."""
    cfg = _rule_run_config(tmp_path)
    full = train(replace(cfg, out=str(tmp_path / "full")), quiet=True)
    rule = full["authors_rule"]
    assert rule["checks"] >= 3 and rule["fired"] >= 1 and rule["file"] == "authors-rule.pt"
    saved = load_checkpoint(tmp_path / "full" / "checkpoints" / "authors-rule.pt")
    assert saved["authors_rule"]["episode"] == rule["saved"]["episode"]
    assert saved["meta"]["step"] == rule["saved"]["step"] and set(saved) >= {"actor", "critic", "meta"}

    cut = replace(cfg, out=str(tmp_path / "cut"))
    assert train(cut, quiet=True, stop_after=40000) == {"stopped_at": 40000}
    state = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")["authors_rule"]
    stale = tmp_path / "cut" / "checkpoints" / "authors-rule.pt"
    stale.write_bytes((tmp_path / "cut" / "checkpoints" / "last.pt").read_bytes())  # as if saved after the checkpoint
    resumed = train(cut, quiet=True, resume=True)
    assert resumed["authors_rule"] == rule
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")["authors_rule"]
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")["authors_rule"]
    assert _same(a, b)
    assert _same(saved, load_checkpoint(stale))
    assert state["episodes"] < a["episodes"]  # the kill fell inside the run's episodes


def test_the_artifact_learner_has_no_rule(tmp_path):
    """Without thresholds (the artifact learner) no rule runs and done.json says nothing about one."""
    cur = tmp_path / "c.toml"
    cur.write_text('name = "c"\n[[stages]]\nroom = "baseEnv"\nsteps = 1200\nfreeze = []\n')
    cfg = replace(TrainConfig(), method=str(cur), profile="paper", num_envs=4, frames_per_batch=600, minibatch=600,
                  epochs=1, checkpoint_every=600, out=str(tmp_path / "run"))
    summary = train(cfg, quiet=True)
    assert "authors_rule" not in summary and not (tmp_path / "run" / "checkpoints" / "authors-rule.pt").exists()
    assert "authors_rule" not in load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.numpy().tobytes() == b.numpy().tobytes()
    return a == b
