"""Wrappers for safe RL.

`SafetyGymnasiumStep` gives a `SafeNavEnv` (or any env whose info holds a per-step "cost") the step of
Safety-Gymnasium and OmniSafe, `(obs, reward, cost, terminated, truncated, info)`:

    import gymnasium as gym
    from safenav.wrappers import SafetyGymnasiumStep

    env = SafetyGymnasiumStep(gym.make("safenav:SafeNav/FinalEnvReleased-v0"))
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(0)

Safety-Gymnasium itself cannot be installed beside Gymnasium 1.x (each of its releases pins Gymnasium
0.26 or 0.28), so this is the way in for code written against its API.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class SafetyGymnasiumStep(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """`step` returns `(obs, reward, cost, terminated, truncated, info)`, the cost read from `info["cost"]`
    (1.0 for a step with a contact, 0.0 otherwise); `reset` is unchanged."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: Any) -> tuple[Any, float, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "cost" not in info:
            raise KeyError("the wrapped env's info has no 'cost': SafetyGymnasiumStep needs an env that reports "
                           "a per-step cost in info['cost'] (SafeNavEnv does)")
        return obs, reward, float(np.asarray(info["cost"])), terminated, truncated, info
