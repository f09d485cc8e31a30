"""A step's reward, from the preset's reward terms and what happened in the step.

The paper's reward (section 3): the reach reward at the goal, the crash reward on a collision, and
otherwise the progress term psi x (d_prev - d), the decrease of the straight-line goal distance d over the
step, in the preset's unit. A new term is one field in the preset file's [reward] table (and in `Reward`)
and one line here.
"""

from __future__ import annotations

import numpy as np

from .preset import Preset


def step_reward(preset: Preset, success: np.ndarray, collision: np.ndarray, old_distance: np.ndarray,
                distance: np.ndarray) -> np.ndarray:
    """The rewards (float32, one per slot) of a step whose outcomes are `success` and `collision` (bool
    arrays) and in which the goal distance went from `old_distance` to `distance` (metres, float64)."""
    r = preset.reward
    # "normalised": d is the observation's distance input before clipping, distance / the sensor's scale.
    # The build's reward does not clip the change either.
    unit = 1.0 if r.progress_unit == "metre" else preset.sensor.goal_distance_scale
    progress = r.progress_scale * ((old_distance - distance) / unit)
    return np.where(success, r.reach, np.where(collision, r.crash, progress)).astype(np.float32)
