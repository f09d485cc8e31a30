"""`artifact weights`: what a network's weights say about its training (safenav_artifact.forensics).

For each SOURCE (a checkpoint .pt, an ONNX actor .onnx, one of the authors' released networks
authors:e2e, authors:tol, authors:ft, or a run folder runs/<run>/):

- the Frobenius norm of each weight matrix, actor and critic ("actor.0" is the first hidden
  layer, as a curriculum's `freeze = [0]` counts them; the last is the output layer);
- the duplicated-input check: in a layout where two beams point the same way (`released`: the
  last two, both straight back) their first-layer columns keep the difference they were
  initialised with, and a Kolmogorov-Smirnov test says whether it is the one PyTorch's default
  initialisation leaves ("default init: yes") or not;
- for a run folder, its stage checkpoints in training order with each layer's relative change
  over the stage: a layer frozen in a stage moves only by Adam's momentum (well under 1 %), so
  the stage after which it stops moving is the one it was frozen at.

The layout comes from the checkpoint's meta (`released` for the authors' networks); an ONNX
file has none, so give --preset for its check. Exit codes: 0; 1 when a network fails the
duplicated-input check; 2 for a source that cannot be read.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

DRIFT = 0.01
"""A relative change under this over a stage reads as "not trained in it" (frozen layers of the authors'
learner move 0.2-0.5 % by Adam's momentum; trained ones 5 % and more)."""


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="layer norms and the duplicated-input check of networks and runs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sources", nargs="+", metavar="SOURCE",
                   help="a checkpoint .pt, an ONNX actor .onnx, authors:e2e|tol|ft, or a run folder")
    p.add_argument("--preset", help="the layout of the duplicated-input check (default: the network's own)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact import forensics as F

    if args.preset is not None:
        from safenav.preset import get_preset

        get_preset(args.preset)  # an unknown preset: exit 2, naming the known ones
    readings: list[dict[str, Any]] = []
    for source in args.sources:
        if Path(source).is_dir():
            nets = F.run_networks(source)
            rows = [F.read(n, args.preset) for n in nets]
            stages = [(n, r) for n, r in zip(nets, rows, strict=True) if n.name.split("/")[-1].startswith("stage-")]
            for (prev, _), (net, row) in zip(stages, stages[1:], strict=False):
                row["moved"] = F.moved(prev, net)
            readings.append({"run": source, "networks": rows})
        else:
            readings.append(F.read(F.load_network(source), args.preset))
    flat = [r for x in readings for r in (x["networks"] if "run" in x else [x])]
    failed = [r["name"] for r in flat if r["duplicates"] is not None and not r["duplicates"]["consistent"]]
    if args.json:
        print(json.dumps({"readings": readings, "failed": failed}, sort_keys=True))
        return 1 if failed else 0
    singles = [x for x in readings if "run" not in x]
    if singles:
        _table(singles)
    for x in readings:
        if "run" in x:
            print(f"run {x['run']}")
            _table(x["networks"])
    if failed:
        print(f"not from default initialisation in its layout: {', '.join(failed)}")
    return 1 if failed else 0


def _table(rows: list[dict[str, Any]]) -> None:
    layers = list(rows[0]["norms"])
    width = max(len(r["name"]) for r in rows)
    print(f"  {'network':<{width}}  {'step':>9}  " + "  ".join(f"{k:>9}" for k in layers) + "  default init")
    for r in rows:
        step = "" if r["step"] is None else f"{r['step']:,}"
        d = r["duplicates"]
        init = ("n/a (no duplicated inputs)" if r["preset"] else "n/a (no layout: --preset)") if d is None else (
            f"{'yes' if d['consistent'] else 'NO'} (max {d['max_abs']:.3f} of {d['bound']:.3f}, p = {d['p_value']:.3g})")
        print(f"  {r['name']:<{width}}  {step:>9}  " + "  ".join(f"{r['norms'][k]:9.2f}" for k in layers) + f"  {init}")
        if "moved" in r:
            marks = [f"{100 * r['moved'][k]:8.1f}%" + ("*" if r["moved"][k] < DRIFT else " ") for k in layers
                     if k in r["moved"]]
            print(f"  {'  moved in the stage':<{width}}  {'':>9}  " + " ".join(marks))
    if any("moved" in r for r in rows):
        print(f"  (* under {100 * DRIFT:.0f} %: not trained in that stage)")
