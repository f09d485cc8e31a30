"""The authors' learner without TorchRL's per-call machinery: a direct collection loop and a hand-written update.

`engine="direct"` (the authors' learner, `learner_direct.py`) runs the same algorithm as `engine="torchrl"`:

- `DirectCollector` steps the batched world itself, with the calls TorchRL's `Collector` makes
  through `ResumableEnv` (one full reset, then per step the policy, the world's step and a reset
  of the slots whose episode ended), so it draws the same spawns and the same `torch.multinomial`
  samples. Fed the same policy it returns the same batch, bit for bit (tested).
- `FastPolicy` is the collection policy in one compiled call, drawing its actions as
  `torch.multinomial` does, from the same generator.
- `MCUpdate` is `_mc_update` (normalised Monte-Carlo returns, `epochs` full-batch gradient steps of
  the clipped PPO loss, critic MSE and entropy bonus, Adam) written out by hand: the forward pass of
  both networks, the loss and its gradient with respect to the logits and the value in one compiled
  pass over the rows, and the backward pass as matrix products. Its gradients are the autograd
  gradients of `ClipPPOLoss` up to float rounding (tested).
- tanh is a rational approximation (`bias_tanh_`), at a fifth to a tenth of `torch.tanh`'s cost here.

Float rounding differs from the TorchRL path (another tanh, other summation orders), so a run of
either engine is its own run; each is bit-identical with itself.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numba
import numpy as np
import torch
from torch import nn

from safenav.world import OUTCOME_COLLISION, OUTCOME_NONE, OUTCOME_SUCCESS

# -- tanh ------------------------------------------------------------------------

# The rational approximation of Eigen's `generic_fast_tanh_float` (MPL-2.0): x * P(x^2) / Q(x^2) on
# [-7.905, 7.905], +-1 beyond, x itself below 4e-4. Measured against float64 tanh over [-10, 10]: at most
# 4.6 ulp (2.7e-7), 1.0 ulp on average; torch.tanh: 0.5 and 0.2.
_A = tuple(np.float32(v) for v in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05,
                                   5.12229709037114e-08, -8.60467152213735e-11, 2.00018790482477e-13,
                                   -2.76076847742355e-16))
_B = tuple(np.float32(v) for v in (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04,
                                   1.19825839466702e-06))
_CLAMP, _TINY = np.float32(7.90531110763549805), np.float32(4e-4)
# Fused multiply-adds and no care for the sign of zero; NaN and inf kept as IEEE has them (a NaN loss must show),
# and exact division (no reciprocal approximation).
_FAST = {"nsz", "contract"}


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _tanh(x0):  # pragma: no cover (compiled)
    a1, a3, a5, a7, a9, a11, a13 = _A
    b0, b2, b4, b6 = _B
    x = -_CLAMP if x0 < -_CLAMP else x0
    x = _CLAMP if x > _CLAMP else x
    x2 = x * x
    p = x2 * a13 + a11
    p = x2 * p + a9
    p = x2 * p + a7
    p = x2 * p + a5
    p = x2 * p + a3
    p = x2 * p + a1
    q = x2 * b6 + b4
    q = x2 * q + b2
    q = x2 * q + b0
    return x0 if abs(x0) < _TINY else x * p / q


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", boundscheck=False)
def _bias_tanh(a: np.ndarray, b: np.ndarray) -> None:  # pragma: no cover (compiled)
    """a[i, j] = tanh(a[i, j] + b[j]) in place (a: (n, m) C-contiguous float32)."""
    n, m = a.shape
    for i in range(n):
        for j in range(m):
            a[i, j] = _tanh(a[i, j] + b[j])


def bias_tanh_(t: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """tanh(t + bias) in place on a contiguous float32 (n, m) tensor, within 4.6 ulp of the exact value."""
    if t.dtype != torch.float32 or t.dim() != 2 or not t.is_contiguous():
        raise TypeError("bias_tanh_ takes a contiguous float32 matrix")
    b = torch.zeros(t.shape[1]) if bias is None else bias
    _bias_tanh(t.detach().numpy(), b.detach().numpy())
    return t


# -- the loss and its gradient ------------------------------------------------------


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _ppo_rows(logits, value, action, old_logp, ret, lo, hi, c_ent, c_val, d_logits, d_value, sums):  # pragma: no cover
    """Per row: the clipped objective, entropy and value error; their gradient w.r.t. logits and value.

    The mean loss is -mean(min(r A, clip(r) A)) + c_val mean((V - R)^2) - c_ent mean(H), with
    r = exp(log pi(a) - old log pi(a)) clipped in log space to [lo, hi] (as ClipPPOLoss) and
    A = R - V (V not differentiated there). The objective's gradient flows through r A where
    r A <= clip(r) A (autograd's choice of the first operand of a tie), else it is 0.
    sums: objective, critic, entropy, kl (old - new log-probability), clipped count (float64).
    """
    n, k = logits.shape
    inv_n = 1.0 / n
    lp = np.empty(k)  # the row's log-probabilities
    pr = np.empty(k)  # and probabilities
    for i in range(n):
        m = logits[i, 0]
        for j in range(1, k):
            m = max(m, logits[i, j])
        s = 0.0
        for j in range(k):
            pr[j] = math.exp(np.float64(logits[i, j]) - m)
            s += pr[j]
        log_s = math.log(s)
        ent = 0.0
        for j in range(k):
            lp[j] = logits[i, j] - m - log_s
            pr[j] /= s
            ent -= pr[j] * lp[j]
        a = action[i]
        logp = lp[a]
        v = np.float64(value[i, 0])
        adv = ret[i] - v
        lw = logp - old_logp[i]
        lwc = min(max(lw, lo), hi)
        g1 = math.exp(lw) * adv
        g2 = math.exp(lwc) * adv
        d_lw = -g1 * inv_n if g1 <= g2 else 0.0
        for j in range(k):
            d = c_ent * inv_n * pr[j] * (lp[j] + ent) - d_lw * pr[j]
            if j == a:
                d += d_lw
            d_logits[i, j] = d
        err = v - ret[i]
        d_value[i, 0] = 2.0 * c_val * inv_n * err
        sums[0] -= min(g1, g2)
        sums[1] += err * err
        sums[2] += ent
        sums[3] += old_logp[i] - logp
        sums[4] += 1.0 if lwc != lw else 0.0


# -- the update ---------------------------------------------------------------------


def _linears(net: nn.Sequential) -> list[nn.Linear]:
    layers = list(net)
    if len(layers) % 2 != 1 or not all(isinstance(m, nn.Linear if k % 2 == 0 else nn.Tanh)
                                       for k, m in enumerate(layers)):
        raise TypeError(f"the direct engine runs `mlp` networks (Linear, Tanh, ..., Linear), got {net}")
    return layers[::2]


@dataclass
class Batch:
    """One update's data, flat over (slot, time) in the collector's order: what `MCUpdate` reads."""

    observation: torch.Tensor  # (B, obs) float32
    action: torch.Tensor  # (B,) int64
    log_prob: torch.Tensor  # (B,) float32, of the policy that collected the batch
    returns: torch.Tensor  # (B,) float32, normalised Monte-Carlo returns


class MCUpdate:
    """The authors' update (`utils_ppo._mc_update`) written out: forward, loss gradient and backward by hand.

    Each epoch is one gradient step on the full batch, the loss of `ClipPPOLoss` as the authors'
    learner configures it. Every activation and gradient lives in buffers made once per batch size
    (fresh multi-megabyte tensors cost page faults on every call). Parameters that do not require a
    gradient (a frozen layer) get none computed: with the run-wide Adam they keep the zero gradient
    that torch 1.x's `zero_grad()` left them (`utils_ppo._step`), so Adam's momentum still moves them,
    as in the TorchRL engine.
    """

    def __init__(self, actor_net: nn.Sequential, critic_net: nn.Sequential, optim: torch.optim.Optimizer, cfg):
        self.nets = (_linears(actor_net), _linears(critic_net))
        if self.nets[1][-1].out_features != 1:
            raise TypeError("the critic must have one output")
        self.optim, self.cfg = optim, cfg
        self.params = [p for g in optim.param_groups for p in g["params"]]
        eps = torch.tensor(cfg.clip)  # the clip bounds as ClipPPOLoss computes them (float32 log1p)
        self.lo, self.hi = float((-eps).log1p()), float(eps.log1p())
        self._rows = -1

    def _workspace(self, n: int) -> None:
        if n == self._rows:
            return
        # Per network: each hidden layer's output, the output, and the gradient w.r.t. each of them.
        self.hidden = [[torch.empty(n, lin.out_features) for lin in layers[:-1]] for layers in self.nets]
        self.out = [torch.empty(n, layers[-1].out_features) for layers in self.nets]
        self.d_hidden = [[torch.empty(n, lin.out_features) for lin in layers[:-1]] for layers in self.nets]
        self.d_out = [torch.empty(n, layers[-1].out_features) for layers in self.nets]
        self.grad_in = [torch.empty(layers[0].in_features, layers[0].out_features) for layers in self.nets]
        self._rows = n

    def __call__(self, batch: Batch) -> np.ndarray:
        """`cfg.epochs` gradient steps; the logged quantities averaged over them (`utils_ppo.LOGGED` order)."""
        x = batch.observation.contiguous()
        n = x.shape[0]
        self._workspace(n)
        act = batch.action.numpy()
        old = batch.log_prob.to(torch.float64).numpy()
        ret = batch.returns.to(torch.float64).numpy()
        cfg = self.cfg
        totals = np.zeros(6)
        for _ in range(cfg.epochs):
            self._forward(x)
            sums = np.zeros(5)
            _ppo_rows(self.out[0].numpy(), self.out[1].numpy(), act, old, ret, self.lo, self.hi,
                      float(cfg.entropy_coef), float(cfg.value_coef), self.d_out[0].numpy(), self.d_out[1].numpy(),
                      sums)
            logged = np.array([sums[0], cfg.value_coef * sums[1], -cfg.entropy_coef * sums[2], sums[3], sums[4],
                               sums[2]]) / n
            if not np.isfinite(logged[:3].sum()):
                from .utils_ppo import LOSS_KEYS, TrainingError

                bad = [k for k, v in zip(LOSS_KEYS, logged[:3], strict=True) if not math.isfinite(v)]
                raise TrainingError(f"non-finite loss ({', '.join(bad) or 'total'}); stopping before the "
                                    "optimizer step, earlier checkpoints are untouched")
            self._backward(x)
            if cfg.max_grad_norm > 0:  # 0 = no clipping (the authors' learner)
                nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
            self.optim.step()
            totals += logged
        return totals / cfg.epochs

    @torch.no_grad()
    def _forward(self, x: torch.Tensor) -> None:
        for layers, hidden, out in zip(self.nets, self.hidden, self.out, strict=True):
            h = x
            for lin, buf in zip(layers[:-1], hidden, strict=True):
                h = bias_tanh_(torch.mm(h, lin.weight.t(), out=buf), lin.bias)
            torch.addmm(layers[-1].bias, h, layers[-1].weight.t(), out=out)

    @torch.no_grad()
    def _backward(self, x: torch.Tensor) -> None:
        """Gradients into each trainable parameter's .grad; frozen ones keep a zero gradient (or none)."""
        for k, (layers, hidden, d_hidden, d_out) in enumerate(zip(self.nets, self.hidden, self.d_hidden, self.d_out,
                                                                  strict=True)):
            d = d_out  # the loss's gradient w.r.t. layer j's output, before its tanh
            sums = None  # d's column sums, where the tanh-gradient pass made them
            for j in range(len(layers) - 1, -1, -1):
                w, b = layers[j].weight, layers[j].bias
                below = hidden[j - 1] if j else x
                if not w.requires_grad:
                    _zero_grad(w)
                elif j == 0:  # the input layer's odd width (53): x^T d and a transposed copy is faster (measured)
                    _grad(w).copy_(torch.mm(below.t(), d, out=self.grad_in[k]).t())
                else:
                    torch.mm(d.t(), below, out=_grad(w))
                if not b.requires_grad:
                    _zero_grad(b)
                elif sums is None:
                    torch.sum(d, 0, out=_grad(b))
                else:
                    _grad(b).copy_(torch.from_numpy(sums))
                if not any(p.requires_grad for m in layers[:j] for p in m.parameters()):
                    for m in layers[:j]:  # frozen from here down: nothing below needs the chain rule
                        for p in m.parameters():
                            _zero_grad(p)
                    break
                d = torch.mm(d, w, out=d_hidden[j - 1])
                sums = np.zeros(d.shape[1])
                _tanh_grad(d.numpy(), below.numpy(), sums)


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", boundscheck=False)
def _tanh_grad(d: np.ndarray, y: np.ndarray, sums: np.ndarray) -> None:  # pragma: no cover (compiled)
    """d *= 1 - y^2 in place (a gradient through tanh, from its output y), and d's column sums (float64)."""
    n, m = d.shape
    for i in range(n):
        for j in range(m):
            v = d[i, j] * (1 - y[i, j] * y[i, j])
            d[i, j] = v
            sums[j] += v


def _grad(p: nn.Parameter) -> torch.Tensor:
    """p.grad, made (zeros) when p has none yet: the buffer a gradient is written into."""
    if p.grad is None:
        p.grad = torch.zeros_like(p)
    return p.grad


def _zero_grad(p: nn.Parameter) -> None:
    """torch 1.x `zero_grad()`: a gradient p holds is zeroed, none is made."""
    if p.grad is not None:
        p.grad.zero_()


@numba.njit(cache=True, error_model="numpy")
def _mc_rows(reward: np.ndarray, terminated: np.ndarray, gamma: float, out: np.ndarray) -> None:  # pragma: no cover
    n, t_max = reward.shape
    for k in range(n):
        acc = 0.0
        for t in range(t_max - 1, -1, -1):
            acc = (0.0 if terminated[k, t] else acc * gamma) + reward[k, t]
            out[k, t] = acc


def mc_returns(reward: np.ndarray, terminated: np.ndarray, gamma: float) -> np.ndarray:
    """`utils_ppo.mc_returns` on (N, T) arrays: the same float64 sums in the same order (bit-identical, tested)."""
    out = np.empty(reward.shape, np.float64)
    _mc_rows(reward.astype(np.float64), np.ascontiguousarray(terminated), float(gamma), out)
    return out.astype(np.float32)


def direct_update(data: Rollout, update: MCUpdate, optim: torch.optim.Optimizer, cfg) -> dict[str, float]:
    """`utils_ppo.ppo_update` for the authors' learner on a `DirectCollector` batch: the same steps.

    Rewards scaled for the learner, zero gradients kept for the run-wide Adam, normalised Monte-Carlo
    returns (mean 0, std 1, +1e-7, in torch as before), then `update`'s `cfg.epochs` gradient steps.
    """
    from .utils_ppo import LOGGED, _keep_zero_grads

    reward = data.reward if cfg.reward_scale == 1.0 else \
        (torch.from_numpy(data.reward) * cfg.reward_scale).numpy()  # the float32 product of the TorchRL engine
    if cfg.optimizer_scope == "run":
        _keep_zero_grads(optim)
    ret = torch.from_numpy(mc_returns(reward, data.terminated, cfg.gamma)).reshape(-1)
    ret = (ret - ret.mean()) / (ret.std() + 1e-7)
    batch = Batch(torch.from_numpy(data.observation.reshape(-1, data.observation.shape[-1])),
                  torch.from_numpy(data.action.reshape(-1)), torch.from_numpy(data.log_prob.reshape(-1)), ret)
    means = update(batch)
    return {k.replace("kl_approx", "kl"): float(v) for k, v in zip(LOGGED, means, strict=True)}


# -- collection ---------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _sample_rows(logits, exponential, action, log_prob):  # pragma: no cover (compiled)
    """Per row: the log-softmax (float64), float32 probabilities p, and `torch.multinomial`'s one draw.

    torch draws one sample a row as argmax(p / q), q ~ Exp(1) filled into a tensor shaped like p
    (the Gumbel-max trick), the first index on ties; `exponential` is that q, drawn by the caller
    with the same call on the same generator.
    """
    n, k = logits.shape
    for i in range(n):
        m = logits[i, 0]
        for j in range(1, k):
            m = max(m, logits[i, j])
        s = 0.0
        for j in range(k):
            s += math.exp(np.float64(logits[i, j]) - m)
        lse = m + math.log(s)
        a, top = 0, np.float32(-1.0)
        for j in range(k):
            r = np.float32(math.exp(logits[i, j] - lse)) / exponential[i, j]
            if r > top or r != r:  # argmax: the first maximum; a NaN wins
                a, top = j, r
                if r != r:
                    break
        action[i] = a
        log_prob[i] = logits[i, a] - lse


class FastPolicy:
    """The actor's sampled actions on a few rows, compiled: `utils_ppo._SampleActions` without torch's calls.

    float32 products, the tanh of `MCUpdate`, a float64 log-softmax, then the draw
    of `torch.multinomial(probs, 1, True)` (`_sample_rows`) on the exponential variates that call draws,
    drawn by the same call on torch's global generator: the same random numbers from the same stream, so
    the same actions wherever the probabilities agree (tested against `torch.multinomial`). Each batch is
    collected by the networks of the last update (`refresh`).
    """

    def __init__(self, actor_net: nn.Sequential):
        self.linears = _linears(actor_net)
        self.refresh()

    def refresh(self) -> None:
        """Take the actor's current weights (`DirectCollector` does at every batch: the networks of the
        last update collect it, as the authors' frozen copy of the policy made at each update)."""
        self.weights = tuple(np.ascontiguousarray(lin.weight.detach().numpy().T) for lin in self.linears)
        self.biases = tuple(lin.bias.detach().numpy().copy() for lin in self.linears)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.act(obs)

    def act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actions int64 (N,), their log-probabilities float32 (N,)) for float32 observations (N, obs)."""
        n = len(obs)
        action, log_prob = np.empty(n, np.int64), np.empty(n, np.float32)
        draws = torch.empty(n, self.linears[-1].out_features).exponential_(1).numpy()
        _act_rows(np.ascontiguousarray(obs, np.float32), self.weights, self.biases, draws, action, log_prob)
        return action, log_prob


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", boundscheck=False)
def _act_rows(obs, weights, biases, draws, action, log_prob):  # pragma: no cover (compiled)
    """The MLP (weights transposed, (in, out); tanh between layers) on each row, then `_sample_rows`."""
    n = obs.shape[0]
    h = obs
    last = len(weights) - 1
    for layer in range(last + 1):
        w, b = weights[layer], biases[layer]
        fan_in, fan_out = w.shape
        out = np.zeros((n, fan_out), np.float32)
        for i in range(n):
            for k in range(fan_in):
                x = h[i, k]
                for j in range(fan_out):
                    out[i, j] += x * w[k, j]
            for j in range(fan_out):
                out[i, j] = out[i, j] + b[j] if layer == last else _tanh(out[i, j] + b[j])
        h = out
    _sample_rows(h, draws, action, log_prob)


@dataclass
class Rollout:
    """One batch of `DirectCollector`: arrays (N slots, T steps), the layout of TorchRL's [N, T] batches."""

    observation: np.ndarray  # (N, T, obs) float32: what the policy saw
    action: np.ndarray  # (N, T) int64
    log_prob: np.ndarray  # (N, T) float32
    reward: np.ndarray  # (N, T) float32, of the step
    terminated: np.ndarray  # (N, T) bool: crash or goal
    done: np.ndarray  # (N, T) bool: terminated or timed out
    success: np.ndarray  # (N, T) bool
    collision: np.ndarray  # (N, T) bool

    def numel(self) -> int:
        return self.action.size


class DirectCollector:
    """TorchRL's `Collector` over a `ResumableEnv`, as a plain loop over its world.

    The same calls in the same order: one full reset (or the restored episodes of a resume), then
    per step the policy on every slot's observation, one world step, and a respawn of the slots whose
    episode ended; every action goes into the env's log, so a checkpoint can replay the stage. Batches
    of `frames_per_batch` steps (N slots x T steps) until `total_frames`; episodes run on across
    batches. `policy(obs) -> (actions, log-probabilities)`, numpy in and out; a policy with a `refresh()`
    is refreshed at the start of each batch.
    """

    def __init__(self, env, policy, *, frames_per_batch: int, total_frames: int):
        n = env.world.n
        if frames_per_batch % n or total_frames % frames_per_batch:
            raise ValueError(f"frames_per_batch={frames_per_batch} must be a multiple of the {n} slots and divide "
                             f"total_frames={total_frames}")
        self.env, self.policy = env, policy
        self.steps, self.batches = frames_per_batch // n, total_frames // frames_per_batch
        self._started = False

    def __iter__(self) -> Iterator[Rollout]:
        for _ in range(self.batches):
            yield self._collect()

    def shutdown(self) -> None:
        """Nothing to release (the env lives with its stage); here so callers treat both collectors alike."""

    @torch.no_grad()
    def _collect(self) -> Rollout:
        env, w, t_max = self.env, self.env.world, self.steps
        if not self._started:
            env.first_reset()
            self._started = True
        if hasattr(self.policy, "refresh"):
            self.policy.refresh()
        n = w.n
        # time-major while collecting (each step writes whole rows), slot-major (N, T) in the batch
        obs = np.empty((t_max, n, w.obs.shape[1]), np.float32)
        action = np.empty((t_max, n), np.int64)
        log_prob = np.empty((t_max, n), np.float32)
        reward = np.empty((t_max, n), np.float32)
        outcome = np.empty((t_max, n), np.int8)  # what SafeNavBatchEnv's done flags are made of
        for t in range(t_max):
            obs[t] = w.obs
            action[t], log_prob[t] = self.policy(obs[t])
            env.log_actions(action[t])
            reward[t] = w.step(action[t]).reward
            outcome[t] = w.outcome
            ended = np.flatnonzero(w.needs_reset)
            if len(ended):
                env.respawn(ended)

        def slots(x):
            return np.ascontiguousarray(x.swapaxes(0, 1))

        outcome = slots(outcome)
        success, collision = outcome == OUTCOME_SUCCESS, outcome == OUTCOME_COLLISION
        return Rollout(slots(obs), slots(action), slots(log_prob), slots(reward), success | collision,
                       outcome != OUTCOME_NONE, success, collision)
