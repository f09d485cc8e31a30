"""Verification speed: five estimates at +-0.1 % / 99 % and sub-boxes bounded per second.

Uses a seeded random 53-64-64-64-6 tanh network (torch default init) and the paper's
Theta0..Theta4 compiled for the paper preset. Goals: all five estimates in
under 1.5 s on one core; at least 150,000 sub-boxes bounded per second with linear
relaxation.

Realizable states: the committed paper run's E2E seed-0 best model (else the random
network) over the six test rooms: states drawn until every property has 10,000 that meet
its precondition (qualifying states per second, candidate poses per second), then certified
radii (full CROWN, batched bisection) for the first 1,000 of each (certificates per second).
Goal: the whole of it in under 60 s on one core.
"""

from __future__ import annotations

import argparse
import time

ESTIMATE_GOAL_S = 1.5  # all five estimates, one core
BOXES_GOAL_PER_S = 150_000  # sub-boxes bounded a second with CROWN-IBP
REALIZABLE_GOAL_S = 60.0  # the realizable-state part, one core


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: one core)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random network")
    parser.add_argument("--bound-seconds", type=float, default=3.0, help="seconds of branch and bound per method")
    parser.add_argument("--realizable-states", type=int, default=10_000,
                        help="qualifying realizable states per property (default 10000; 0 skips this part)")
    parser.add_argument("--certify-states", type=int, default=1_000,
                        help="states per property whose radius is certified (default 1000)")
    parser.add_argument("--model", default=None,
                        help="network for the realizable part (default: results/paper's e2e-s0 best model)")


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
        "estimate_goal_s": ESTIMATE_GOAL_S,
        "estimate_goal_met": estimate_seconds < ESTIMATE_GOAL_S,
    }
    rates = {}
    for method in V.METHODS:
        b = V.certified_bracket(net, problems[0], V.BracketConfig(time_budget=args.bound_seconds, method=method))
        rates[method] = round(b.boxes / b.seconds)
    # "Linear relaxation" throughput: CROWN-IBP (interval intermediate bounds, CROWN on the property rows).
    result["boxes_per_s"] = rates["crown-ibp"]
    result["boxes_per_s_by_method"] = rates
    result["boxes_goal_per_s"] = BOXES_GOAL_PER_S
    result["boxes_goal_met"] = rates["crown-ibp"] >= BOXES_GOAL_PER_S
    if args.realizable_states > 0:
        result["realizable"] = _realizable(args, net)
    return result


def _realizable(args: argparse.Namespace, random_net) -> dict:
    import safenav_recipes.verification as V
    from safenav.preset import PAPER
    from safenav_recipes.evaluation import TEST_ROOMS
    from safenav_recipes.verification import certify as C
    from safenav_recipes.verification import realizable as R

    from .evaluate import _paper_checkpoint

    model = args.model or _paper_checkpoint()
    net = V.load_network(model) if model else random_net
    wall0, cpu0 = time.perf_counter(), time.process_time()
    sampler = R.StateSampler(TEST_ROOMS, PAPER)
    setup = time.perf_counter() - wall0
    pres = [R.Precondition.of(p, PAPER) for p in V.load_properties()]
    states = R.sample_states(sampler, pres, R.SampleConfig(target=args.realizable_states, seed=args.seed))
    rates = R.realizable_rates(net, states)
    n_states = sum(len(p.states.room) for p in states.per_property)
    t1, c1 = time.perf_counter(), time.process_time()
    certs, boxes = 0, 0
    for ps in states.per_property:
        cert = C.certify(net, ps.pre.compiled, ps.states.obs[: args.certify_states])
        certs, boxes = certs + len(cert.radius), boxes + cert.boxes
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    cert_wall, cert_cpu = time.perf_counter() - t1, time.process_time() - c1
    return {
        "model": str(model) if model else "random network",
        "rooms": list(TEST_ROOMS),
        "states_per_property": args.realizable_states,
        "qualifying_states": n_states,
        "candidate_poses": states.candidates,
        "setup_seconds": round(setup, 3),
        "sample_seconds": round(states.seconds, 3),
        "states_per_s": round(n_states / states.seconds),
        "candidates_per_s": round(states.candidates / states.seconds),
        "certificates": certs,
        "certify_seconds": round(cert_wall, 3),
        "certify_cpu_seconds": round(cert_cpu, 3),
        "certificates_per_s": round(certs / cert_wall, 1),
        "certify_boxes_per_s": round(boxes / cert_wall),
        "rates": {p.pre.prop.name: r["total"]["rate"] for p, r in zip(states.per_property, rates, strict=True)},
        "seconds": round(wall, 3),
        "cpu_seconds": round(cpu, 3),
        "sample_cpu_seconds": round(c1 - cpu0, 3),
        "goal_s": REALIZABLE_GOAL_S,
        "goal_met": wall < REALIZABLE_GOAL_S,
    }
