"""PPO building blocks for the learners (`learner_torchrl.py`, `learner_direct.py`) and `train.py`:
models, loss, optimizer, buffer, resumable env, one update.

TorchRL sota-implementations style: the script and the learners stay thin and read top to bottom,
the pieces live here. Everything is on the CPU and single-threaded (see
docs/fidelity.md: bit-identical results need a fixed thread count).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, set_skip_existing
from torch import nn
from torch.nn import functional as F
from torchrl.data import Categorical, Composite
from torchrl.envs import ExplorationType
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from safenav.torchrl_env import SafeNavBatchEnv

from .policy import hidden_linear, mlp


class TrainingError(RuntimeError):
    """Training cannot go on (a NaN loss, a checkpoint that does not fit the run)."""


# -- environment -------------------------------------------------------------

class ResumableEnv(SafeNavBatchEnv):
    """`SafeNavBatchEnv` whose in-flight episodes can be saved and put back bit for bit.

    The collector resets all slots once when it starts; after `restore_on_next_reset`
    that first full reset keeps the saved episodes instead of drawing new ones, so a
    resumed run continues the very episodes the interrupted one was in.

    PhysX integrates each robot's link poses step by step; they drift from what the joint
    state gives by rounding (~1e-7), and neither `NavWorld.state_dict()` nor PhysX's own
    packed state (`PhysxCpuSystem.pack()`: root pose and velocity, qpos, qvel, drive targets)
    holds them, nor can they be set. So the env logs every action of the stage, and a resume
    rebuilds the world by replaying them from the stage's first reset: the same calls on the
    same fresh world give the same PhysX state, drift included. The run that goes on is not
    touched at a checkpoint. The replayed world is compared with the saved state, key by key.
    """

    _pending = False  # a restored state waits for the collector's first full reset

    def close(self, *, raise_if_closed: bool = True) -> None:
        # A Collector closes its env once its frames are done, but training still saves this stage's
        # episodes after that; the env is dropped with its stage instead, and the scene with it.
        self.is_closed = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.preset.n_actions > 256:
            raise TrainingError(f"{self.preset.n_actions} actions do not fit the uint8 action log")
        # Every action since the stage's first reset, one (N,) uint8 row a step; None once the log
        # cannot be complete (resumed from a file without one).
        self._actions: list[np.ndarray] | None = []

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super()._step(tensordict)
        self.log_actions(tensordict.get("action").numpy())
        return out

    def log_actions(self, actions: np.ndarray) -> None:
        """Append one step's actions (N,) to the stage's log (what a checkpoint replays)."""
        if self._actions is not None:
            self._actions.append(actions.astype(np.uint8))  # < 256 actions (checked)

    def first_reset(self) -> None:
        """The collector's first full reset, for a collector that steps `world` itself: the restored
        episodes when `restore_on_next_reset` was called, else a new episode in every slot."""
        self._reset(None)

    def respawn(self, slots: np.ndarray) -> None:
        """New episodes in `slots` (whose episodes ended), as the collector's masked reset draws them."""
        self.world.reset_slots(slots, [self._rngs[k] for k in slots])
        self.world.observe(slots)

    def episode_state(self, *, with_actions: bool = True) -> dict:
        """Everything that decides the future of the running episodes, as tensors and plain data.

        {"world": `NavWorld.state_dict()`, "rng": the spawn generators' states, "actions": every
        action since the stage's first reset, uint8 (steps, N); empty with `with_actions=False`,
        for a checkpoint no run resumes into the middle of (a stage's end), or when this env was
        resumed from a file without a log}.
        """
        n = self.world.n
        log = self._actions if with_actions else None
        actions = np.stack(log) if log else np.zeros((0, n), np.uint8)
        return {"world": self.world.state_dict(), "rng": self.rng_state(), "actions": torch.from_numpy(actions)}

    def restore_on_next_reset(self, state: dict) -> None:
        """Put the `episode_state()` of a checkpoint into this env; the collector's first full reset keeps it.

        Checked and applied now, so a state that does not fit raises TrainingError before any collection.
        With an action log (checkpoints of this version), the world is rebuilt by replaying it and must
        match the saved state bit for bit; without one (older files), the saved joint state is loaded,
        which continues the episodes up to PhysX's link drift (~1e-7).
        """
        w = self.world
        try:
            legacy = "world" not in state  # written before the world had its own state_dict
            world = _legacy_world_state(state, w) if legacy else state["world"]
            if len(world["pose"]) != w.n or len(state["rng"]) != w.n:
                raise ValueError(f"it holds {len(world['pose'])} env slots, this run has {w.n}")
            actions = state.get("actions")
            if actions is not None and len(actions):
                self._replay(actions, world, state["rng"])
            else:
                self._actions = None  # the steps before this point are unknown: later files hold no log
                w.load_state_dict(world)
                if legacy:
                    w.observe()  # those files hold no observations; every slot was mid-episode, so rescan all
                self.set_rng_state(state["rng"])
        except (KeyError, IndexError, TypeError, ValueError) as e:
            raise TrainingError(f"checkpoint episodes do not fit this run: {type(e).__name__}: {e}") from None
        self._pending = True

    def _replay(self, actions, world: dict, rng: list) -> None:
        """Rebuild the world from the stage's first reset and its action log, as the collector drove it."""
        if not (isinstance(actions, torch.Tensor) and actions.dtype == torch.uint8 and actions.dim() == 2
                and actions.shape[1] == self.world.n):
            raise ValueError(f"'actions' must be a uint8 tensor (steps, {self.world.n})")
        log = actions.numpy()
        if int(log.max()) >= self.preset.n_actions:
            raise ValueError(f"'actions' holds action {int(log.max())}, this preset has {self.preset.n_actions}")
        w = self.world
        # The calls of SafeNavBatchEnv._reset/_step, in the collector's order: one full reset, then
        # each step followed by a reset of the slots whose episode ended.
        every = np.arange(w.n)
        w.reset_slots(every, [self._rngs[k] for k in every])
        w.observe(every)
        for row in log:
            w.step(row.astype(np.int64))
            done = np.flatnonzero(w.needs_reset)
            if len(done):
                w.reset_slots(done, [self._rngs[k] for k in done])
                w.observe(done)
        self._actions = list(log)
        now = w.state_dict()
        for k, v in world.items():
            saved = np.asarray(v.numpy() if hasattr(v, "numpy") else v)
            if k not in now or not np.array_equal(now[k].numpy(), saved, equal_nan=True):
                raise ValueError(f"replaying its {len(log)} action steps does not reproduce world state {k!r} "
                                 "(another SAPIEN/PhysX build?)")
        if self.rng_state() != list(rng):
            raise ValueError(f"replaying its {len(log)} action steps does not reproduce the spawn generators")

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if not self._pending or (mask is not None and not bool(mask.all())):
            return super()._reset(tensordict, **kwargs)
        self._pending = False
        return self._output(self.world.obs, reward=None)


def _legacy_world_state(state: dict, world) -> dict:
    """The world state of an older checkpoint: {"arrays": {...}, "robots": [{"qpos", "qvel", "drive"}]}."""
    out = {k: np.asarray(v) for k, v in state["arrays"].items()}
    out.setdefault("parked", np.zeros(len(state["robots"]), bool))  # training never parks
    out.setdefault("obs", np.zeros((len(state["robots"]), world.obs.shape[1]), np.float32))  # rescanned
    for key in ("qpos", "qvel", "drive"):
        out[key] = np.array([r[key] for r in state["robots"]], np.float32)  # drive: float32 values as float64
    return out


# -- models ------------------------------------------------------------------

def make_networks(obs_size: int, hidden: tuple[int, ...], n_actions: int
                  ) -> tuple[nn.Sequential, nn.Sequential]:
    """The paper's actor (logits of a softmax policy) and a separate critic of the same shape, in that order
    (the order in which they draw their initial weights from torch's RNG)."""
    return mlp(obs_size, hidden, n_actions), mlp(obs_size, hidden, 1)


def tensordict_modules(actor_net: nn.Sequential, critic_net: nn.Sequential
                       ) -> tuple[ProbabilisticActor, ValueOperator]:
    """The two networks as the TensorDict modules that TorchRL's losses and collectors call (the same
    parameters)."""
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"], spec=Composite(action=Categorical(actor_net[-1].out_features, dtype=torch.int64)),
        distribution_class=torch.distributions.Categorical, return_log_prob=True, default_interaction_type=ExplorationType.RANDOM,
        # the logits come from our own network: argument checks only cost time (same values, same samples)
        distribution_kwargs={"validate_args": False},
    )
    critic = ValueOperator(critic_net, in_keys=["observation"])
    return actor, critic


def make_models(obs_size: int, hidden: tuple[int, ...], n_actions: int
                ) -> tuple[nn.Sequential, nn.Sequential, ProbabilisticActor, ValueOperator]:
    """`make_networks` and their `tensordict_modules`: actor_net, critic_net, actor, critic."""
    actor_net, critic_net = make_networks(obs_size, hidden, n_actions)
    return actor_net, critic_net, *tensordict_modules(actor_net, critic_net)


class _SampleActions(nn.Module):
    """Logits, a sampled action and its log-probability: what `ProbabilisticActor` computes when sampling.

    The same tensor operations in the same order, called directly: each of `mlp`'s
    layers as `F.linear` and `torch.tanh` (what `nn.Linear` and `nn.Tanh` call), then
    `torch.distributions.Categorical`'s own steps: normalised logits, their softmax, one
    `torch.multinomial` draw, the normalised logit of the action. At a few rooms a step,
    module and distribution dispatch cost more than the arithmetic.
    """

    def __init__(self, actor_net: nn.Sequential) -> None:
        super().__init__()
        self.actor_net = actor_net
        layers = list(actor_net)
        shape_ok = len(layers) % 2 == 1 and all(
            isinstance(m, nn.Linear if k % 2 == 0 else nn.Tanh) for k, m in enumerate(layers))
        if not shape_ok:
            raise TypeError(f"the collection policy runs `mlp` networks (Linear, Tanh, ..., Linear), got {actor_net}")
        self._linears: list[nn.Linear] = layers[::2]  # the modules themselves: their weights as training moves them

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = observation
        for lin in self._linears[:-1]:
            x = torch.tanh(F.linear(x, lin.weight, lin.bias))
        logits = F.linear(x, self._linears[-1].weight, self._linears[-1].bias)
        normalised = logits - logits.logsumexp(dim=-1, keepdim=True)
        probs = torch.softmax(normalised, dim=-1)
        action = torch.multinomial(probs.reshape(-1, probs.shape[-1]), 1, True).T.reshape(logits.shape[:-1])
        return logits, action, normalised.gather(-1, action.unsqueeze(-1)).squeeze(-1)


def collection_policy(actor_net: nn.Sequential) -> TensorDictModule:
    """The collector's policy: the actor's sampled actions with one plain module call per step.

    The same arithmetic and the same `torch.multinomial` draw as the
    `ProbabilisticActor` (so the same logits, actions and log-probabilities, bit
    for bit, tested), without its per-call tensordict and distribution
    bookkeeping, which at 4 rooms a step is most of a step's policy cost. The
    loss keeps the `ProbabilisticActor`.
    """
    return TensorDictModule(_SampleActions(actor_net), in_keys=["observation"],
                            out_keys=["logits", "action", "action_log_prob"])


def make_loss(actor: ProbabilisticActor, critic: ValueOperator, cfg) -> tuple[GAE | None, ClipPPOLoss]:
    """The advantage module (GAE, or None for Monte-Carlo returns) and TorchRL's clipped PPO loss.

    `functional=False` runs the actor and critic modules as they are instead of
    swapping their parameters into them on every call: the same tensors and the
    same arithmetic, less bookkeeping. With Monte-Carlo returns the advantages are
    used as given (the authors' learner does not normalise them again).
    """
    mc = cfg.returns == "mc"
    adv = None if mc else GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    loss = ClipPPOLoss(
        actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip,
        entropy_coeff=cfg.entropy_coef, critic_coeff=cfg.value_coef,
        loss_critic_type="l2", normalize_advantage=not mc, functional=False,
        log_explained_variance=False,
    )
    return adv, loss


def freeze(net: nn.Sequential, layers: tuple[int, ...]) -> list[nn.Parameter]:
    """Mark hidden `layers` of `net` frozen; return the parameters left trainable."""
    frozen = set()
    for k in layers:
        lin = hidden_linear(net, k)
        for p in lin.parameters():
            p.requires_grad_(False)
            frozen.add(id(p))
    for p in net.parameters():
        if id(p) not in frozen:
            p.requires_grad_(True)
    return [p for p in net.parameters() if id(p) not in frozen]


def make_optimizer(actor_net: nn.Sequential, critic_net: nn.Sequential, frozen: tuple[int, ...], cfg, *,
                   freeze_critic: bool | None = None, previous: torch.optim.Adam | None = None,
                   fused: bool = False) -> torch.optim.Adam:
    """Freeze a stage's layers; return the Adam that trains the stage.

    `fused` takes torch's fused Adam (one kernel per parameter, the same update rule, other
    rounding: the direct learner's); else the foreach Adam the TorchRL learner's results were made with.

    `optimizer_scope="stage"`: a fresh Adam over the trainable parameters only;
    frozen parameters are not in it at all (Adam's moments would otherwise keep
    moving them after their gradient stops). `optimizer_scope="run"` (the authors'
    code): one Adam over every parameter for the whole curriculum, `previous` when
    given. `freeze_critic` (the stage's own flag) overrides `cfg.freeze_critic`.
    """
    actor_params = freeze(actor_net, frozen)
    critic_params = freeze(critic_net, frozen if (cfg.freeze_critic if freeze_critic is None else freeze_critic) else ())
    if cfg.optimizer_scope == "run":
        if previous is not None:
            return previous
        actor_params, critic_params = list(actor_net.parameters()), list(critic_net.parameters())
    groups = [{"params": actor_params, "lr": cfg.lr}, {"params": critic_params, "lr": cfg.critic_lr}]
    if fused:
        return torch.optim.Adam(groups, lr=cfg.lr, fused=True)
    # foreach: the same per-element arithmetic as the single-tensor loop (bit-identical, tested), fewer calls
    return torch.optim.Adam(groups, lr=cfg.lr, foreach=True)


# -- one PPO update ----------------------------------------------------------

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")
LOGGED = (*LOSS_KEYS, "kl_approx", "clip_fraction", "entropy")
_LOSS_INPUTS = ("observation", "action", "action_log_prob", "advantage", "value_target")


def ppo_update(data: TensorDictBase, adv: GAE | None, loss_module: ClipPPOLoss, optim: torch.optim.Optimizer,
               cfg) -> dict[str, float]:
    """`cfg.epochs` passes over one batch; the mean losses, KL and clip fraction.

    `cfg.returns == "gae"` (the artifact's learner): GAE once per batch, then each
    epoch is one random permutation of the batch cut into minibatches. The
    permutations are the ones TorchRL's `SamplerWithoutReplacement` drew in the
    replay-buffer loop this replaces (one `torch.randperm` per epoch, plus the one
    it drew eagerly when the last epoch ran out), so results are the same bit for
    bit, while the minibatches are slices of one gathered copy per epoch.

    `cfg.returns == "mc"` (the authors' learner): normalised Monte-Carlo returns,
    and every epoch one gradient step on the full batch; see `_mc_update`.
    """
    scale = cfg.reward_scale
    if scale != 1.0:  # learner-side only: the task's rewards are unchanged
        data.set(("next", "reward"), data.get(("next", "reward")) * scale)
    if cfg.optimizer_scope == "run":
        _keep_zero_grads(optim)
    if cfg.returns == "mc":
        return _mc_update(data, loss_module, optim, cfg)
    with torch.no_grad():
        data = adv(data)  # once per batch (CleanRL); the advantages are then normalised per minibatch
    flat = data.select(*_LOSS_INPUTS).reshape(-1)
    n, mb = flat.shape[0], cfg.minibatch
    perms = [torch.randperm(n) for _ in range(cfg.epochs + 1)]  # the last one is unused but keeps the RNG stream
    params = [p for g in optim.param_groups for p in g["params"]]
    sums = torch.zeros(len(LOGGED))
    steps = 0
    for perm in perms[:-1]:
        shuffled = flat[perm]
        for start in range(0, n, mb):
            sums += _step(loss_module, shuffled[start:start + mb], optim, params, cfg)
            steps += 1
    return _mean_losses(sums, steps)


def _step(loss_module: ClipPPOLoss, batch: TensorDictBase, optim: torch.optim.Optimizer,
          params: list[nn.Parameter], cfg) -> torch.Tensor:
    """One gradient step; the logged quantities of its loss.

    With the run-wide Adam, gradients are zeroed in place as torch 1.x's
    `zero_grad()` did in the authors' code: a frozen parameter keeps a zero
    gradient, so Adam's momentum still moves it for a few dozen steps after its
    freeze, as in their runs.
    """
    out = loss_module(batch)
    total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    if not torch.isfinite(total):
        bad = [k for k in LOSS_KEYS if not torch.isfinite(out[k])]
        raise TrainingError(f"non-finite loss ({', '.join(bad) or 'total'}); stopping before the "
                            "optimizer step, earlier checkpoints are untouched")
    optim.zero_grad(set_to_none=cfg.optimizer_scope != "run")
    total.backward()
    if cfg.max_grad_norm > 0:  # 0 = no clipping (the authors' learner)
        nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
    optim.step()
    return torch.stack([out[k].detach().float().mean() for k in LOGGED])


def _keep_zero_grads(optim: torch.optim.Optimizer) -> None:
    """Give a zero gradient to every parameter Adam has stepped but that holds none (after a resume).

    Under torch 1.x's `zero_grad()` a parameter that once had a gradient keeps a
    zero one, and Adam keeps stepping it; a resumed run has lost those tensors, so
    without this its frozen weights would stop drifting where the uninterrupted
    run's still drift.
    """
    for g in optim.param_groups:
        for p in g["params"]:
            if p.grad is None and optim.state.get(p):
                p.grad = torch.zeros_like(p)


def _mean_losses(sums: torch.Tensor, steps: int) -> dict[str, float]:
    return {k.replace("kl_approx", "kl"): v for k, v in zip(LOGGED, (sums / steps).tolist(), strict=True)}


def mc_returns(reward: torch.Tensor, terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """Discounted returns, computed backwards along each env's row of a [envs, T, 1] batch.

    As the authors' PPO.py: the sum restarts at a terminal step (crash or goal);
    a timeout is not terminal, so its return runs on into the next episode's
    first steps of the row; nothing is bootstrapped at the row's end.
    Accumulated in float64 (the authors summed Python floats), returned as float32.
    """
    r = reward.squeeze(-1).to(torch.float64)
    term = terminated.squeeze(-1)
    out = torch.empty_like(r)
    acc = torch.zeros(r.shape[0], dtype=torch.float64)
    for t in range(r.shape[1] - 1, -1, -1):
        acc = torch.where(term[:, t], 0.0, acc * gamma) + r[:, t]
        out[:, t] = acc
    return out.to(torch.float32).unsqueeze(-1)


def _mc_update(data: TensorDictBase, loss_module: ClipPPOLoss, optim: torch.optim.Optimizer, cfg) -> dict[str, float]:
    """The authors' update: normalised MC returns, then `cfg.epochs` full-batch gradient steps.

    The critic regresses the normalised returns (mean 0, std 1, +1e-7 as the
    authors); the advantage is normalised return - V(s), with V from the current
    critic at every epoch, detached and not normalised again.
    """
    ret = mc_returns(data.get(("next", "reward")), data.get(("next", "terminated")), cfg.gamma).reshape(-1, 1)
    ret = (ret - ret.mean()) / (ret.std() + 1e-7)
    flat = data.select("observation", "action", "action_log_prob").reshape(-1)
    flat.set("value_target", ret)
    critic_net = loss_module.critic_network.module
    obs = flat.get("observation")
    params = [p for g in optim.param_groups for p in g["params"]]
    sums = torch.zeros(len(LOGGED))
    for _ in range(cfg.epochs):
        # One critic forward per epoch, as the authors' loop: V with its graph for the critic's loss, detached
        # for the advantage; skip_existing makes ClipPPOLoss use this "state_value" instead of a second forward.
        v = critic_net(obs)
        flat.set("state_value", v)
        flat.set("advantage", ret - v.detach())
        with set_skip_existing(True):
            sums += _step(loss_module, flat, optim, params, cfg)
    return _mean_losses(sums, cfg.epochs)


# -- evaluation --------------------------------------------------------------

@torch.no_grad()
def rollout_return(actor_net: nn.Module, room: str, preset: str, *, num_envs: int = 16, steps: int = 300,
                   seed: int = 1234) -> float:
    """Mean reward per step of `actor_net` (sampled actions) on a fixed seeded rollout.

    Seeds both the spawns and the action sampling, so two calls on the same
    weights give the same number; used to check that training improves a policy.
    """
    env = SafeNavBatchEnv(room, num_envs, preset=preset, seed=seed, shortest_paths=False)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    total = 0.0
    for _ in range(steps):
        logits = actor_net(td["observation"])
        action = torch.multinomial(torch.softmax(logits, -1), 1, generator=gen).squeeze(-1)
        out, td = env.step_and_maybe_reset(td.set("action", action))
        total += float(out["next", "reward"].sum())
    return total / (num_envs * steps)

