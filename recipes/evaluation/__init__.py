"""The paper's test protocol: seeded episodes in each room, batched rollouts, per-episode rows, summaries.

One rule of the protocol per module (docs/evaluation.md explains them):

- `seeding`: episode e of (room, seed) starts from `draw_spawn(room, default_rng([seed, e]))`,
  and samples its actions from its own uniforms, `default_rng([seed, e, 1])`, by the softmax's
  inverse CDF: every checkpoint meets the same episodes, whatever the slot, batch or worker.
- `policies`: which actor is evaluated (a checkpoint, an ONNX file, the authors' `authors:<name>`
  networks), checked against its preset and hashed; torch actors run in float64.
- `rollout`: jobs run in one batched world per room; finished slots are refilled, then parked.
- `workers`: the work split into tasks, run in-process or in worker processes (results do not
  depend on the split).
- `summary`: the per-episode table and one row per (checkpoint, room), with 95% intervals.
- `files`: episodes.parquet, summary.csv and summary.json, each written atomically.
- `config` and `run`: what is asked (all checked before any episode runs) and `evaluate`.
"""

from ..protocol import TEST_ROOMS
from .config import EvalConfig, EvaluationError
from .files import (
    EPISODES_FILE,
    SUMMARY_CSV,
    SUMMARY_FORMAT,
    SUMMARY_JSON,
    relabel,
    summary_document,
    write_results,
)
from .policies import Policy, PolicySource, check_policy, load_policy
from .rollout import Job, rollout
from .run import EvalResult, evaluate
from .seeding import action_uniforms, episode_spawn, select_actions
from .summary import OUTCOMES, mean_ci, rate_ci, room_difficulty, summarize
from .workers import resolve_workers

__all__ = [
    "EPISODES_FILE", "OUTCOMES", "SUMMARY_CSV", "SUMMARY_FORMAT", "SUMMARY_JSON", "TEST_ROOMS",
    "EvalConfig", "EvalResult", "EvaluationError", "Job", "Policy", "PolicySource",
    "action_uniforms", "check_policy", "episode_spawn", "evaluate", "load_policy", "mean_ci",
    "rate_ci", "relabel", "resolve_workers", "rollout", "room_difficulty", "select_actions",
    "summarize", "summary_document", "write_results",
]
