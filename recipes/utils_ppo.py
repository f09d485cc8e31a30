"""PPO building blocks for `train.py`: models, loss, optimizer, buffer, resumable env, one update.

TorchRL sota-implementations style: the script stays thin and reads top to bottom,
the pieces live here. Everything is on the CPU and single-threaded (see
docs/fidelity.md: bit-identical results need a fixed thread count).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import (
    Categorical,
    Composite,
    LazyTensorStorage,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)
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

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.preset.n_actions > 256:
            raise TrainingError(f"{self.preset.n_actions} actions do not fit the uint8 action log")
        # Every action since the stage's first reset, one (N,) uint8 row a step; None once the log
        # cannot be complete (resumed from a file without one).
        self._actions: list[np.ndarray] | None = []

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super()._step(tensordict)
        if self._actions is not None:
            self._actions.append(tensordict.get("action").numpy().astype(np.uint8))  # < 256 actions (checked)
        return out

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

def make_models(obs_size: int, hidden: tuple[int, ...], n_actions: int
                ) -> tuple[nn.Sequential, nn.Sequential, ProbabilisticActor, ValueOperator]:
    """The paper's actor (logits, softmax policy) and a separate critic of the same shape."""
    actor_net = mlp(obs_size, hidden, n_actions)
    critic_net = mlp(obs_size, hidden, 1)
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"], spec=Composite(action=Categorical(n_actions, dtype=torch.int64)),
        distribution_class=torch.distributions.Categorical, return_log_prob=True, default_interaction_type=ExplorationType.RANDOM,
    )
    critic = ValueOperator(critic_net, in_keys=["observation"])
    return actor_net, critic_net, actor, critic


def make_loss(actor: ProbabilisticActor, critic: ValueOperator, cfg) -> tuple[GAE, ClipPPOLoss]:
    adv = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    loss = ClipPPOLoss(
        actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip,
        entropy_coeff=cfg.entropy_coef, critic_coeff=cfg.value_coef,
        loss_critic_type="l2", normalize_advantage=True,
    )
    return adv, loss


def make_buffer(frames_per_batch: int, minibatch: int) -> TensorDictReplayBuffer:
    """One batch, sampled in minibatches without replacement (one pass = one epoch)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                                  sampler=SamplerWithoutReplacement(), batch_size=minibatch)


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


def make_optimizer(actor_net: nn.Sequential, critic_net: nn.Sequential, frozen: tuple[int, ...],
                   cfg) -> torch.optim.Adam:
    """Adam over the trainable parameters only, rebuilt per stage.

    Frozen parameters are not in the optimizer at all: Adam's moments would
    otherwise keep moving them after their gradient stops.
    """
    actor_params = freeze(actor_net, frozen)
    critic_params = freeze(critic_net, frozen if cfg.freeze_critic else ())
    return torch.optim.Adam([{"params": actor_params, "lr": cfg.lr},
                             {"params": critic_params, "lr": cfg.critic_lr}], lr=cfg.lr)


# -- one PPO update ----------------------------------------------------------

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")


def ppo_update(data: TensorDictBase, adv: GAE, loss_module: ClipPPOLoss, optim: torch.optim.Optimizer,
               buffer: TensorDictReplayBuffer, cfg) -> dict[str, float]:
    """`cfg.epochs` passes over one batch; the mean losses, KL and clip fraction."""
    scale = cfg.reward_scale
    if scale != 1.0:  # learner-side only: the task's rewards are unchanged
        data.set(("next", "reward"), data.get(("next", "reward")) * scale)
    with torch.no_grad():
        data = adv(data)  # once per batch (CleanRL); the advantages are then normalised per minibatch
    # Only what the loss reads goes into the buffer: sampling copies every key.
    buffer.empty()
    buffer.extend(data.select("observation", "action", "action_log_prob", "advantage", "value_target",
                              "state_value").reshape(-1))
    params = [p for g in optim.param_groups for p in g["params"]]
    logged = (*LOSS_KEYS, "kl_approx", "clip_fraction", "entropy")
    sums = torch.zeros(len(logged))
    n = 0
    for _ in range(cfg.epochs):
        for batch in buffer:
            out = loss_module(batch)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            if not torch.isfinite(total):
                bad = [k for k in LOSS_KEYS if not torch.isfinite(out[k])]
                raise TrainingError(f"non-finite loss ({', '.join(bad) or 'total'}); stopping before the "
                                    "optimizer step, earlier checkpoints are untouched")
            optim.zero_grad(set_to_none=True)
            total.backward()
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optim.step()
            sums += torch.stack([out[k].detach().float().mean() for k in logged])
            n += 1
    sums = (sums / n).tolist()
    return {k.replace("kl_approx", "kl"): v for k, v in zip(logged, sums, strict=True)}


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

