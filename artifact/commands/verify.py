"""`artifact verify`: violation rates of a policy network against behavioural properties.

    artifact verify --model actor.onnx --theta all --json
    artifact verify --model actor.onnx --property p.vnnlib --mode estimate,bracket,prove

Per property: a Monte-Carlo estimate with an exact confidence interval, a certified
bracket [L, U] from bound propagation with branch and bound, and optionally the original
ProVe tool's (unsound) answer. See docs/verification.md.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

from safenav_artifact.cli import BadInput

MODES = ("estimate", "bracket", "prove")


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="violation rates of a network (estimate, certified bracket, ProVe)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True,
                   help="actor as .onnx, a training checkpoint, or one of the authors' released networks "
                        "authors:e2e, authors:tol, authors:ft (released layout)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--theta", help='"all" or indices such as "0,2" of the paper\'s Theta properties')
    which.add_argument("--property", action="append", metavar="FILE.vnnlib", help="a VNN-LIB property (repeatable)")
    p.add_argument("--properties-file", help="TOML file of properties by meaning (default: the paper's)")
    p.add_argument("--preset", default=None,
                   help="observation layout and action table for --theta (paper|paper-normalised|released; "
                        "default: the model's own preset, paper for ONNX files)")
    p.add_argument("--mode", default="estimate,bracket", help="comma list of estimate, bracket, prove")
    p.add_argument("--half-width", type=float, default=0.001, help="estimate half-width (default 0.001 = +-0.1 %%)")
    p.add_argument("--confidence", type=float, default=0.99, help="confidence level of the estimate interval")
    p.add_argument("--time-budget", type=float, default=10.0, help="seconds per property for bracket and prove")
    p.add_argument("--max-boxes", type=int, default=None,
                   help="sub-boxes per property for the bracket: a budget that gives the same bracket on any machine")
    p.add_argument("--bound-method", default="crown", help="bracket bounds: interval, crown-ibp or crown")
    p.add_argument("--prove-estimator", default="sample", help="ProVe mode bounds: sample (semi-formal) or interval")
    p.add_argument("--seed", type=int, default=0, help="seed of the estimate and ProVe samples")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: the kernels are small, extra threads mostly add overhead)")
    p.add_argument("--out", help="write the JSON result to this file (atomically)")
    p.add_argument("--write-vnnlib", metavar="DIR", help="also write the checked properties as VNN-LIB files here")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def _problems(args, V, n_out: int):
    from safenav.preset import get_preset

    if args.property:
        return [V.read_vnnlib(f) for f in args.property]
    try:
        preset = get_preset(args.preset)
    except ValueError as e:
        raise BadInput(str(e)) from None
    props = V.load_properties(args.properties_file)
    if args.theta.strip() == "all":
        chosen = list(props)
    else:
        try:
            idx = [int(t) for t in args.theta.split(",")]
        except ValueError:
            raise BadInput(f'--theta must be "all" or a comma list of indices, got {args.theta!r}') from None
        bad = [i for i in idx if not 0 <= i < len(props)]
        if bad:
            raise BadInput(f"--theta indices {bad} out of range 0..{len(props) - 1}")
        chosen = [props[i] for i in idx]
    return [V.compile_property(p, preset) for p in chosen]


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def run(args: argparse.Namespace) -> int:
    import torch

    import safenav_recipes.verification as V

    torch.set_num_threads(max(1, args.threads))
    modes = [m.strip() for m in args.mode.split(",") if m.strip()]
    unknown = [m for m in modes if m not in MODES]
    if unknown or not modes:
        raise BadInput(f"--mode: unknown {unknown}; choose from {list(MODES)}")
    if args.bound_method not in V.METHODS:
        raise BadInput(f"--bound-method must be one of {list(V.METHODS)}")
    if args.prove_estimator not in ("sample", "interval"):
        raise BadInput("--prove-estimator must be sample or interval")
    try:
        net = V.load_network(args.model)
        if args.preset is None and not args.property:
            from safenav_recipes.checkpoint import model_preset

            args.preset = model_preset(args.model) or "paper"
        problems = _problems(args, V, net.n_out)
        for p in problems:
            V.check_dimensions(p, net.n_in, net.n_out)
        if args.write_vnnlib:
            Path(args.write_vnnlib).mkdir(parents=True, exist_ok=True)
            for p in problems:
                V.write_vnnlib(p, Path(args.write_vnnlib) / f"{p.name}.vnnlib")
        est_cfg = V.EstimateConfig(half_width=args.half_width, confidence=args.confidence, seed=args.seed)
        estimates = V.violation_rates(net, problems, est_cfg) if "estimate" in modes else [None] * len(problems)
        rows = []
        for p, est in zip(problems, estimates, strict=True):
            row = {"name": p.name}
            if isinstance(p, V.CompiledProperty):
                row["prove_form"] = p.prove_notation()
            if est is not None:
                row["estimate"] = asdict(est)
            if "bracket" in modes:
                cfg = V.BracketConfig(time_budget=args.time_budget, max_boxes=args.max_boxes, method=args.bound_method)
                row["bracket"] = asdict(V.certified_bracket(net, p, cfg))
            if "prove" in modes:
                cfg = V.ProveConfig(estimator=args.prove_estimator, time_budget=args.time_budget, seed=args.seed)
                row["prove"] = asdict(V.prove_violation_rate(net, p, cfg))
            rows.append(row)
    except V.VerificationInputError as e:
        raise BadInput(str(e)) from None
    except ValueError as e:  # configuration values out of range
        raise BadInput(str(e)) from None
    result = {
        "model": str(args.model),
        "network": net.describe(),
        "preset": None if args.property else args.preset,
        "modes": modes,
        "config": {"threads": args.threads, "half_width": args.half_width, "confidence": args.confidence, "time_budget": args.time_budget, "max_boxes": args.max_boxes,
                   "bound_method": args.bound_method, "prove_estimator": args.prove_estimator, "seed": args.seed},
        "properties": rows,
    }
    text = json.dumps(result, indent=2, sort_keys=True)
    if args.out:
        _write_atomic(Path(args.out), text + "\n")
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        _print_table(result)
    return 0


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def _print_table(result: dict) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=f"violation rate (%) of {result['model']} ({result['network']})")
    t.add_column("property")
    t.add_column("ProVe form")
    t.add_column("estimate [interval]")
    t.add_column("samples", justify="right")
    t.add_column("bracket [L, U]")
    t.add_column("boxes", justify="right")
    t.add_column("ProVe")
    t.add_column("seconds", justify="right")
    for r in result["properties"]:
        e, b, p = r.get("estimate"), r.get("bracket"), r.get("prove")
        secs = sum(x["seconds"] for x in (e, b, p) if x)
        t.add_row(
            escape(r["name"]), escape(r.get("prove_form", "-")),
            f"{_pct(e['rate'])} [{_pct(e['low'])}, {_pct(e['high'])}]" if e else "-",
            str(e["samples"]) if e else "-",
            f"[{_pct(b['lower'])}, {_pct(b['upper'])}]" if b else "-",
            str(b["boxes"]) if b else "-",
            f"{_pct(p['violation_rate'])} ({p['exit_reason']})" if p else "-",
            f"{secs:.1f}",
        )
    Console().print(t)
