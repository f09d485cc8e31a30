"""Verification speed: five estimates at +-0.1 % / 99 % and sub-boxes bounded per second.

Uses a seeded random 53-64-64-64-6 tanh network (torch default init) and the paper's
Theta0..Theta4 compiled for the paper preset. Goals: all five estimates in
under 5 s on one core; at least 50,000 sub-boxes bounded per second with linear
relaxation.
"""

from __future__ import annotations

import argparse
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: one core)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random network")
    parser.add_argument("--bound-seconds", type=float, default=3.0, help="seconds of branch and bound per method")


def run(args: argparse.Namespace) -> dict:
    import torch

    import safenav_recipes.verification as V
    from safenav.preset import PAPER
    from safenav_recipes.policy import mlp

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    net = V.from_torch(mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions))
    problems = list(V.compile_properties(PAPER))
    t0 = time.perf_counter()
    estimates = V.violation_rates(net, problems, V.EstimateConfig(half_width=0.001, confidence=0.99))
    estimate_seconds = time.perf_counter() - t0
    result = {
        "network": net.describe(),
        "threads": args.threads,
        "estimate_seconds": round(estimate_seconds, 3),
        "estimate_samples_per_property": estimates[0].samples,
        "estimate_seconds_per_property": {p.name: round(e.seconds, 3) for p, e in zip(problems, estimates, strict=True)},
        "estimate_goal_met": estimate_seconds < 5.0,
    }
    rates = {}
    for method in V.METHODS:
        b = V.certified_bracket(net, problems[0], V.BracketConfig(time_budget=args.bound_seconds, method=method))
        rates[method] = round(b.boxes / b.seconds)
    # "Linear relaxation" throughput: CROWN-IBP (interval intermediate bounds, CROWN on the property rows).
    result["boxes_per_s"] = rates["crown-ibp"]
    result["boxes_per_s_by_method"] = rates
    result["boxes_goal_met"] = rates["crown-ibp"] >= 50_000
    return result
