"""`artifact verify`: violation rates of a policy network against behavioural properties.

    artifact verify --model actor.onnx --theta all --json
    artifact verify --model actor.onnx --property p.vnnlib --mode estimate,bracket,prove
    artifact verify --model actor.pt --theta all --states realizable --certify-radius --json

Per property: a Monte-Carlo estimate with an exact confidence interval, a certified
bracket [L, U] from bound propagation with branch and bound, and optionally the original
ProVe tool's (unsound) answer. With --states realizable: the violation rate over states the
robot can meet in the rooms (poses drawn over the free space, the preset's lidar), optionally
with certified L-infinity radii around them and the states of evaluation episodes.
See docs/verification.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from safenav_artifact.errors import BadInput

MODES = ("estimate", "bracket", "prove")


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="violation rates of a network (estimate, certified bracket, ProVe)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True,
                   help="actor as .onnx, a training checkpoint, or one of the authors' released networks "
                        "authors:e2e, authors:tol, authors:ft (released layout)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--theta", help='"all" or indices such as "0,2" of the properties in --properties-file '
                                          '(default: the paper\'s Theta0..Theta4, so 0 is Theta0)')
    which.add_argument("--property", action="append", metavar="FILE.vnnlib", help="a VNN-LIB property (repeatable)")
    p.add_argument("--properties-file",
                   help="TOML file of properties by meaning (default: the paper's), or in index form, such as the "
                        "paper's Theta0 as printed: properties/theta0-literal.toml of safenav_recipes.verification")
    p.add_argument("--preset", default=None,
                   help="observation layout and action table for --theta (paper|paper-normalised|released; "
                        "default: the model's own preset, paper for ONNX files)")
    p.add_argument("--mode", default=None,
                   help="comma list of estimate, bracket, prove (default: estimate,bracket; none with --states realizable)")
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
    _add_realizable_arguments(p)
    p.set_defaults(func=run)


def _add_realizable_arguments(p) -> None:
    g = p.add_argument_group("realizable states (--states realizable, with --theta)")
    g.add_argument("--states", choices=("box", "realizable"), default="box",
                   help="box: the property's input box (default); realizable: states drawn in the rooms")
    g.add_argument("--room", action="append", metavar="ROOM",
                   help="room to draw states in (repeatable; default: the six test rooms)")
    g.add_argument("--states-file", metavar="EPISODES.parquet",
                   help="also judge the states visited in these evaluation episodes (re-simulated from their seeds)")
    g.add_argument("--certify-radius", action="store_true",
                   help="certified L-infinity radius around each of the first --certify-states qualifying states")
    g.add_argument("--robot", metavar="NAME_OR_FOLDER",
                   help="the robot whose poses, footprint and lidar make the states (default: the preset's)")
    g.add_argument("--realizable-states", type=int, default=10_000, help="qualifying states per property (10000)")
    g.add_argument("--certify-states", type=int, default=1_000, help="states per property to certify (1000)")
    g.add_argument("--max-candidates", type=int, default=20_000_000,
                   help="stop drawing after this many candidate poses (20000000)")


def _problems(args, V, n_out: int):
    from safenav.preset import get_preset

    if args.property:
        return [V.read_vnnlib(f) for f in args.property]
    preset = get_preset(args.preset)
    from safenav_recipes.verification.index_form import (
        compile_index_property,
        is_index_form,
        load_index_properties,
    )

    index_form = args.properties_file is not None and is_index_form(args.properties_file)
    props = load_index_properties(args.properties_file) if index_form else V.load_properties(args.properties_file)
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
    return [(compile_index_property if index_form else V.compile_property)(p, preset) for p in chosen]


def run(args: argparse.Namespace) -> int:
    import torch

    import safenav_recipes.verification as V

    modes, realizable = _checked_modes(args, V)
    torch.set_num_threads(args.threads)
    progress = _Progress(enabled=not args.json and sys.stderr.isatty())
    try:
        net, problems = _network_and_problems(args, V)
        rows = _box_rows(args, V, net, problems, modes, progress)
        progress.close()  # the realizable stages show their own bars; rich runs one live display at a time
        states_info = _realizable(args, net, problems, rows) if realizable else None
    finally:
        progress.close()  # before any message or table, so the live display does not garble them
    result = _result(args, net, modes, rows, states_info)
    if args.out:
        from safenav_recipes.atomic import write_text

        write_text(args.out, json.dumps(result, indent=2, sort_keys=True) + "\n")  # the usual file mode
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        if modes:
            _print_table(result)
        if states_info is not None:
            _print_realizable(result)
    return 0


def _checked_modes(args, V) -> tuple[list[str], bool]:
    """The modes to run and whether the states are realizable ones; every option checked before any work."""
    from safenav_recipes.run_lock import check_out_file, check_out_folder

    if args.threads < 1:
        raise BadInput(f"--threads must be at least 1, got {args.threads}")
    if args.out:
        check_out_file(args.out)
    if args.write_vnnlib:
        check_out_folder(args.write_vnnlib, "--write-vnnlib")
    realizable = getattr(args, "states", "box") == "realizable"
    mode_text = args.mode if args.mode is not None else ("" if realizable else "estimate,bracket")
    modes = [m.strip() for m in mode_text.split(",") if m.strip()]
    unknown = [m for m in modes if m not in MODES]
    if unknown or (not modes and not realizable):
        raise BadInput(f"--mode: unknown {unknown}; choose from {list(MODES)}")
    if args.bound_method not in V.METHODS:
        raise BadInput(f"--bound-method must be one of {list(V.METHODS)}")
    if args.prove_estimator not in ("sample", "interval"):
        raise BadInput("--prove-estimator must be sample or interval")
    return modes, realizable


def _network_and_problems(args, V):
    """The network and the properties checked against its sizes (written as VNN-LIB with --write-vnnlib)."""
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
    return net, problems


def _box_rows(args, V, net, problems, modes: list[str], progress: _Progress) -> list[dict]:
    """One row per property: the estimate, bracket and ProVe answers over its input box, as --mode asks."""
    est_cfg = V.EstimateConfig(half_width=args.half_width, confidence=args.confidence, seed=args.seed)
    progress.start(("estimate" in modes) + len(problems) * len(set(modes) - {"estimate"}))
    estimates = (progress.run(f"estimate ({len(problems)} properties)", V.violation_rates, net, problems, est_cfg)
                 if "estimate" in modes else [None] * len(problems))
    rows = []
    for p, est in zip(problems, estimates, strict=True):
        row = {"name": p.name}
        if isinstance(p, V.CompiledProperty):
            row["prove_form"] = p.prove_notation()
        if est is not None:
            row["estimate"] = asdict(est)
        if "bracket" in modes:
            cfg = V.BracketConfig(time_budget=args.time_budget, max_boxes=args.max_boxes, method=args.bound_method)
            row["bracket"] = asdict(progress.run(f"{p.name}: bracket", V.certified_bracket, net, p, cfg))
        if "prove" in modes:
            cfg = V.ProveConfig(estimator=args.prove_estimator, time_budget=args.time_budget, seed=args.seed)
            row["prove"] = asdict(progress.run(f"{p.name}: ProVe", V.prove_violation_rate, net, p, cfg))
        rows.append(row)
    return rows


def _result(args, net, modes: list[str], rows: list[dict], states_info: dict | None) -> dict:
    """The JSON result: the model, the settings and the rows."""
    result = {
        "model": str(args.model),
        "network": net.describe(),
        "preset": None if args.property else args.preset,
        "modes": modes,
        "config": {"threads": args.threads, "half_width": args.half_width, "confidence": args.confidence, "time_budget": args.time_budget, "max_boxes": args.max_boxes,
                   "bound_method": args.bound_method, "prove_estimator": args.prove_estimator, "seed": args.seed},
        "properties": rows,
    }
    if states_info is not None:
        result["states"] = states_info
    return result


class _Progress:
    """Steps done out of total, the running step and the elapsed time, live on stderr.

    A rich live display (it redraws from its own thread, so the clock moves during a
    10-second bracket); off for --json and when stderr is not a terminal.
    """

    def __init__(self, enabled: bool) -> None:
        self._enabled = enabled
        self._bar = None

    def start(self, total: int) -> None:
        if not self._enabled or total == 0:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self._bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                             TimeElapsedColumn(), console=Console(stderr=True), transient=True, refresh_per_second=4)
        self._task = self._bar.add_task("verify", total=total)
        self._bar.start()

    def run(self, label: str, fn, *args):
        """fn(*args), shown as the running step `label`."""
        if self._bar is None:
            return fn(*args)
        self._bar.update(self._task, description=label, refresh=True)  # shown at once, however short the step
        result = fn(*args)
        self._bar.advance(self._task)
        return result

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def _print_table(result: dict) -> None:
    from rich.table import Table
    from rich.text import Text

    header = ("property", "ProVe form", "estimate [interval]", "samples", "bracket [L, U]", "boxes", "ProVe", "seconds")
    rows = []
    for r in result["properties"]:
        e, b, p = r.get("estimate"), r.get("bracket"), r.get("prove")
        secs = sum(x["seconds"] for x in (e, b, p) if x)
        rows.append((
            r["name"], r.get("prove_form", "-"),
            f"{_pct(e['rate'])} [{_pct(e['low'])}, {_pct(e['high'])}]" if e else "-",
            str(e["samples"]) if e else "-",
            f"[{_pct(b['lower'])}, {_pct(b['upper'])}]" if b else "-",
            str(b["boxes"]) if b else "-",
            f"{_pct(p['violation_rate'])} ({p['exit_reason']})" if p else "-",
            f"{secs:.1f}",
        ))
    # Plain Text cells: a name or a form such as "[y3,y4]" is not markup. Nothing is cut off with
    # an ellipsis: a file or a pipe gets the table's full width, and on a narrow terminal the
    # cells fold onto more lines.
    t = Table(title=Text(f"violation rate (%) of {result['model']} ({result['network']})"))
    mode_of = {"estimate [interval]": "estimate", "samples": "estimate", "bracket [L, U]": "bracket",
               "boxes": "bracket", "ProVe": "prove"}
    keep = [k for k, name in enumerate(header) if mode_of.get(name, result["modes"][0]) in result["modes"]]
    for k in keep:  # only the columns of the modes that ran
        t.add_column(Text(header[k]), justify="right" if header[k] in ("samples", "boxes", "seconds") else "left",
                     overflow="fold")
    for row in rows:
        t.add_row(*(Text(row[k]) for k in keep))
    _console_for(t).print(t)


def _console_for(table):
    """A terminal's own width; for a file or a pipe, as wide as the table needs, so no line wraps."""
    from rich.console import Console

    if sys.stdout.isatty():
        return Console()
    natural = Console(width=1000).measure(table).maximum  # the table's width with no line wrapped
    return Console(width=max(80, natural))


# -- realizable states ------------------------------------------------------------


def _progress(label: str):
    """A progress bar on stderr for a long stage (silent when stderr is not a terminal)."""
    import contextlib
    import sys

    if not sys.stderr.isatty():
        return contextlib.nullcontext(None)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    @contextlib.contextmanager
    def bar():
        with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=Console(stderr=True), transient=True) as prog:
            task = prog.add_task(label, total=None)
            yield lambda done, total: prog.update(task, completed=done, total=total)

    return bar()


def _clean(v):
    """JSON-ready: numpy scalars to Python, NaN to None."""
    import math

    import numpy as np

    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _realizable(args, net, problems, rows) -> dict:
    """Realizable-state rates (and certificates, episode states) of the --theta properties, into `rows`."""
    import time

    import safenav_recipes.verification as V
    from safenav.preset import get_preset
    from safenav_recipes.evaluation import TEST_ROOMS
    from safenav_recipes.verification import certify as C
    from safenav_recipes.verification import episode_states as E
    from safenav_recipes.verification import over_states
    from safenav_recipes.verification import realizable as R

    if args.property:
        raise BadInput("--states realizable needs --theta: a VNN-LIB box names no sectors to draw states for")
    from safenav_recipes.verification.index_form import is_index_form

    if args.properties_file and is_index_form(args.properties_file):
        raise BadInput("--states realizable needs properties by meaning: an index-form file names no sectors to "
                       "draw states for")
    for name in ("realizable_states", "certify_states", "max_candidates"):
        if getattr(args, name) < 1:
            raise BadInput(f"--{name.replace('_', '-')} must be at least 1")
    if args.seed < 0:  # numpy's own error would not name the option
        raise BadInput(f"--seed must be at least 0 with --states realizable, got {args.seed}")
    try:
        preset = get_preset(args.preset, robot=args.robot)
    except ValueError as e:  # an unknown preset or robot, or a robot folder that does not load
        raise BadInput(f"--robot: {e}" if args.robot else str(e)) from None
    by_name = {p.name: p for p in V.load_properties(args.properties_file)}
    props = [by_name[p.name] for p in problems]
    t0 = time.perf_counter()
    sampler = R.StateSampler(args.room or list(TEST_ROOMS), preset)
    cfg = R.SampleConfig(target=args.realizable_states, max_candidates=args.max_candidates, seed=args.seed)
    with _progress("drawing realizable states") as cb:
        state_set = over_states.draw(props, sampler, cfg, progress=cb)
    ccfg = C.CertifyConfig(method=args.bound_method)
    with _progress("certifying radii" if args.certify_radius else "judging states") as cb:
        measured = over_states.measure(net, state_set, args.confidence,
                                       args.certify_states if args.certify_radius else None, ccfg, progress=cb)
    cert_seconds = 0.0
    for row, m in zip(rows, measured, strict=True):
        row["realizable"] = _clean(m.rates)
        if m.certificates is not None:
            row["certificates"] = _clean({**m.certificates, "method": ccfg.method, "max_radius": ccfg.max_radius,
                                          "rel_tol": ccfg.rel_tol})
            cert_seconds += m.certify_seconds
    pres = [ps.pre for ps in state_set.per_property]
    info = {"kind": "realizable", "rooms": state_set.rooms, "candidates": state_set.candidates,
            "target": cfg.target, "max_candidates": cfg.max_candidates, "seed": cfg.seed,
            "sample_seconds": state_set.seconds, "certify_seconds": cert_seconds,
            "states_per_s": sum(len(p.states.room) for p in state_set.per_property) / state_set.seconds,
            "certify_states": args.certify_states if args.certify_radius else 0}
    if args.states_file:
        with _progress("re-simulating evaluation episodes") as cb:
            visited = E.episode_states(args.model, args.states_file, args.preset, progress=cb, robot=args.robot)
        for row, ep in zip(rows, E.episode_rates(net, pres, visited, args.confidence), strict=True):
            row["episodes"] = _clean(ep)
        info["episodes"] = {"file": str(args.states_file), "episodes": visited["episodes"],
                            "matched": visited["matched"], "states": visited["steps"],
                            "action_selection": visited["action_selection"]}
    info["seconds"] = time.perf_counter() - t0
    return _clean(info)


def _print_realizable(result: dict) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    info = result["states"]
    t = Table(title=f"realizable states in {', '.join(info['rooms'])} ({info['candidates']} candidate poses)")
    for col in ("property", "states", "rate % [interval]", "argmax %", "forbidden mass %",
                "cert. 0.005 %", "cert. 0.01 %", "cert. 0.02 %", "median radius", "episode states rate %"):
        t.add_column(col, justify="left" if col == "property" else "right")
    for r in result["properties"]:
        tot = r["realizable"]["total"]
        c = r.get("certificates")
        e = r.get("episodes", {}).get("total")

        def pct(x):
            return "-" if x is None else f"{100 * x:.2f}"

        t.add_row(escape(r["name"]), str(tot["states"]), f"{pct(tot['rate'])} [{pct(tot['low'])}, {pct(tot['high'])}]",
                  pct(tot["argmax_rate"]), pct(tot["forbidden_mass"]),
                  *(pct(c["certified"][k]["fraction"]) if c else "-" for k in ("0.005", "0.01", "0.02")),
                  f"{c['radius_quantiles']['0.5']:.4f}" if c and c["radius_quantiles"]["0.5"] is not None else "-",
                  f"{pct(e['rate'])} ({e['states']})" if e else "-")
    Console().print(t)

