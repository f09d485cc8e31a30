"""Violation rates over the states a policy visited in its own evaluation episodes, re-simulated.

The episode files hold one row per episode, not its states; every episode is a function of (room, seed,
episode index) and the actor, so its states are recomputed by running it again (the evaluation's
rollout, spawn rule and action draws) and judged as `realizable` judges drawn states.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from safenav.robots import RobotSpec
from safenav.room import get_room

from .errors import VerificationInputError
from .network import Network
from .realizable import Judged, Precondition, Progress, judge


def episode_states(model: str, episodes_file: str, preset_name: str | None = None,
                   progress: Progress | None = None, robot: str | RobotSpec | None = None) -> dict:
    """Re-simulate the evaluation episodes of `model` listed in an episodes file and collect the visited states.

    The episode files hold one row per episode (start, goal, outcome, length), not the states,
    but every episode is a function of (room, seed, episode index) and the actor: the spawn and
    the action uniforms follow the evaluation's seeding rule, and the rollout is the
    evaluation's own. The episodes of `model` are found by the checkpoint's SHA-256 in the
    summary.json beside the file. Each re-simulated episode is compared with its row
    (outcome, steps, path length): a robot grazing an obstacle can move ~1e-4 m differently
    in another batch (docs/evaluation.md), so the match count is reported.

    `robot` names the robot the evaluation ran (default: the preset's).

    Returns {"rooms": {room: obs (n, obs_size) float32 and episode ids}, "episodes", "matched", ...}.
    """
    import json
    from pathlib import Path

    import pyarrow.parquet as pq

    from safenav.preset import get_preset
    from safenav.spawn import draw_spawn
    from safenav_recipes.evaluation import OUTCOMES, check_policy, load_policy, rollout

    path = Path(episodes_file)
    summary_path = path.with_name("summary.json")
    if not path.is_file():
        raise VerificationInputError(f"{path}: episodes file not found")
    if not summary_path.is_file():
        raise VerificationInputError(f"{summary_path}: not found; the episodes file needs its summary.json beside it")
    try:
        summary = json.loads(summary_path.read_text())
        table = pq.read_table(path)
    except Exception as e:  # json and pyarrow raise their own types
        raise VerificationInputError(f"{path}: not a readable evaluation result ({e})") from None
    need = {"checkpoint", "room", "seed", "episode", "outcome", "steps", "path_length"}
    if not need <= set(table.column_names):
        raise VerificationInputError(f"{path}: missing columns {sorted(need - set(table.column_names))}")
    source = check_policy(model, preset_name or "paper")
    paths = [c["path"] for c in summary.get("checkpoints", []) if c.get("sha256") == source.sha256]
    if not paths:
        known = [c.get("path") for c in summary.get("checkpoints", [])]
        raise VerificationInputError(f"{path}: holds no episode of {model} (by SHA-256); it holds {known}")
    greedy = summary.get("action_selection") == "greedy"
    num_envs = int(summary.get("run", {}).get("num_envs", 64))
    rows = table.to_pydict()
    preset = get_preset(source.preset, robot=robot)
    policy = load_policy(source)
    names = {v: k for k, v in OUTCOMES.items()}
    result: dict = {"rooms": {}, "episodes": 0, "matched": 0, "steps": 0, "action_selection": summary.get(
        "action_selection"), "num_envs": num_envs}
    sel_all = [i for i, c in enumerate(rows["checkpoint"]) if c == paths[0]]
    total = len(sel_all)
    done_box = [0]
    for room_name in dict.fromkeys(rows["room"][i] for i in sel_all):
        sel = [i for i in sel_all if rows["room"][i] == room_name]
        jobs = [(0, int(rows["seed"][i]), int(rows["episode"][i])) for i in sel]
        seen: list[np.ndarray] = []

        def recording(obs: np.ndarray, _seen=seen) -> np.ndarray:
            _seen.append(obs.copy())
            return policy(obs)

        def finished(k: int, _done=done_box) -> None:  # rollout reports episodes as they end
            _done[0] += k
            if progress is not None:
                progress(_done[0], total)

        room = get_room(room_name)
        # The evaluation's spawn rule for this robot (rollout's own default draws for the presets' robot).
        spawn_fn = None if robot is None else \
            (lambda seed, e, _room=room: draw_spawn(_room, np.random.default_rng([seed, e]), preset.robot))
        cols = rollout(room, preset, {0: recording}, jobs, num_envs=num_envs, greedy=greedy,
                       progress=finished, spawn_fn=spawn_fn)
        want = {(int(rows["seed"][i]), int(rows["episode"][i])): i for i in sel}
        for s, e, o, st, pl in zip(cols["seed"], cols["episode"], cols["outcome"], cols["steps"],
                                   cols["path_length"], strict=True):
            i = want[(int(s), int(e))]
            result["matched"] += int(names.get(rows["outcome"][i]) == int(o) and rows["steps"][i] == int(st)
                                     and abs(rows["path_length"][i] - float(pl)) < 1e-9)
        obs = np.concatenate(seen) if seen else np.zeros((0, preset.sensor.obs_size), np.float32)
        result["rooms"][room_name] = obs.astype(np.float32)
        result["episodes"] += len(sel)
        result["steps"] += len(obs)
    return result


def episode_rates(net: Network, preconditions: Sequence[Precondition], visited: dict,
                  confidence: float = 0.99) -> list[dict]:
    """Per property: the three judgements over the visited states that meet the precondition, per room and in total.

    Consecutive states of an episode are not independent, so no binomial interval is given
    for them; the counts and rates are exact descriptions of the visited states.
    """
    out = []
    for pre in preconditions:
        per_room = {}
        all_j = []
        for room, obs in visited["rooms"].items():
            q = pre.holds(obs)
            j = judge(net, pre.compiled, obs[q])
            all_j.append(j)
            per_room[room] = _plain_summary(j, len(obs))
        cat = Judged(*(np.concatenate([getattr(j, f) for j in all_j]) if all_j else np.zeros(0)
                       for f in ("violated", "argmax_forbidden", "forbidden_mass")))
        out.append({"total": _plain_summary(cat, visited["steps"]), "rooms": per_room})
    return out


def _plain_summary(j: Judged, visited: int) -> dict:
    n = len(j.violated)
    return {"states": n, "visited": visited, "violations": int(j.violated.sum()),
            "rate": float(j.violated.mean()) if n else math.nan,
            "argmax_violations": int(j.argmax_forbidden.sum()),
            "argmax_rate": float(j.argmax_forbidden.mean()) if n else math.nan,
            "forbidden_mass": float(j.forbidden_mass.mean()) if n else math.nan}
