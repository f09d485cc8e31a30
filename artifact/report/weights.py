"""What the trained networks' weights say, beside the authors' released networks (safenav_artifact.forensics).

For every run: the norms of its hidden layers at each stage checkpoint (when a layer stopped moving) and of
the network compared with the released ones, and the duplicated-input check. The network compared is the
one the authors' checkpoint rule saved last where the folder evaluates it (the released networks are such
networks), else the run's best checkpoint. Per method, the released network of the same paper method (ToL for
every ToL recipe) is set against the seeds' spread: it matches a method when each of the four hidden-layer
norms lies within `MATCH_SDS` standard deviations over seeds of that method's mean.

Writes tables/weights.json, tables/weights.{csv,md,tex} and figures/weight_norms.{png,pdf}.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_json

from .. import forensics as F
from ..layout import ResultsDir
from ..paper_numbers import METHOD_NAMES
from .data import FolderResults
from .tables import write_table

LAYERS = ("actor.0", "actor.1", "critic.0", "critic.1")
"""The hidden layers, which the ToL recipes freeze or leave training."""
MATCH_SDS = 3.0
"""A released network's layer norm matches a method's when within this many standard deviations over seeds."""
WEIGHTS_FILE = "weights.json"
RULE = "authors-rule"


def paper_method(res: FolderResults, method: str) -> str:
    """The paper's method a folder's method is a recipe of (profile `variants`; itself otherwise)."""
    return dict(res.profile.get("variants", ())).get(method, method)


def _compared(res: FolderResults, run: str) -> Path | None:
    rd = ResultsDir(res.out).run(run)
    if RULE in res.profile.get("also_evaluate", ()) and rd.checkpoint(RULE).is_file():
        return rd.checkpoint(RULE)
    best = rd.best(1)
    return best[0] if best else None


def weight_readings(res: FolderResults) -> dict[str, Any]:
    """Per method and run, the norms over its stage checkpoints and of the network compared; per method, the
    spread over seeds and the released network set against it; writes the tables and the figure."""
    released = _released(res)
    methods: dict[str, Any] = {}
    for m in res.methods:
        runs = {}
        for run in res.runs(m):
            folder = ResultsDir(res.out).run(run).path
            if not (folder / "checkpoints").is_dir():
                continue
            nets = F.run_networks(folder)
            stages = [n for n in nets if n.name.split("/")[-1].startswith("stage-")]
            compared = _compared(res, run)
            if compared is not None and not compared.is_file():
                compared = None
            if compared is None and not stages:
                continue  # a folder kept without its checkpoints (a copy of the results for their tables)
            net = F.load_network(compared) if compared is not None else stages[-1]
            check = F.duplicate_check(net, F.duplicated_inputs(net.preset)) if net.preset else None
            runs[run] = {"stages": [{"checkpoint": n.name.split("/")[-1], "step": n.step, "norms": F.layer_norms(n)}
                                    for n in stages],
                         "compared": {"checkpoint": None if compared is None else compared.stem, "step": net.step,
                                      "norms": F.layer_norms(net)},
                         "default_init": None if check is None else check.consistent}
        if runs:
            methods[m] = {"paper_method": paper_method(res, m), "runs": runs,
                          "spread": _spread([r["compared"]["norms"] for r in runs.values()])}
            ref = released.get(methods[m]["paper_method"])
            if ref is not None:
                methods[m]["released"] = _against(ref, methods[m]["spread"])
    out = {"layers": list(LAYERS), "match_sds": MATCH_SDS, "released": released, "methods": methods,
           "order": list(methods)}
    write_json(res.out / "tables" / WEIGHTS_FILE, out)
    if methods:
        _table(res, out)
        weights_figure(res, out)
    return out


def _released(res: FolderResults) -> dict[str, dict[str, float]]:
    """The authors' networks' norms, where the folder's networks share their layout."""
    from safenav_recipes.authors import NETWORKS, PRESET

    if res.profile.get("preset", "paper") != PRESET:
        return {}
    return {name.split(":")[1]: F.layer_norms(F.load_network(name)) for name in NETWORKS}


def _spread(norms: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    out = {}
    for k in norms[0]:
        v = np.array([n[k] for n in norms], float)
        out[k] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else math.nan,
                  "min": float(v.min()), "max": float(v.max()), "n": len(v)}
    return out


def _against(ref: dict[str, float], spread: dict[str, dict[str, float]]) -> dict[str, Any]:
    """The released network's norms against a method's seeds: z per layer, and whether every layer matches."""
    z = {k: (ref[k] - spread[k]["mean"]) / spread[k]["sd"] if spread[k]["sd"] > 0 else math.nan for k in LAYERS}
    return {"norms": {k: ref[k] for k in LAYERS}, "z": z,
            "matches": all(abs(v) <= MATCH_SDS for v in z.values()) if all(math.isfinite(v) for v in z.values())
            else None}


def _table(res: FolderResults, w: dict[str, Any]) -> None:
    rows = []
    for m in w["order"]:
        x = w["methods"][m]
        cells = [f"{x['spread'][k]['mean']:.2f} [{x['spread'][k]['min']:.2f}, {x['spread'][k]['max']:.2f}]"
                 for k in LAYERS]
        ref = x.get("released")
        rel = "-" if ref is None else ", ".join(f"{ref['norms'][k]:.2f} ({ref['z'][k]:+.1f} sd)" for k in LAYERS)
        matches = "-" if ref is None or ref["matches"] is None else ("yes" if ref["matches"] else "no")
        init = [r["default_init"] for r in x["runs"].values()]
        rows.append([METHOD_NAMES[m], *cells, rel, matches,
                     "-" if None in init else f"{sum(init)} of {len(init)}"])
    checkpoint = "the network the authors' rule saved last" if RULE in res.profile.get("also_evaluate", ()) \
        else "each run's best checkpoint"
    write_table(res.out / "tables", "weights",
                ["Method", *[f"{k} norm" for k in LAYERS], "released network of its paper method (z)",
                 "matches", "default initialisation"], rows,
                f"Frobenius norms of the hidden layers' weights ({checkpoint}): mean [min, max] over training seeds; "
                f"the released network of the same paper method with its distance from the mean in standard "
                f"deviations over seeds; it matches when every layer lies within {MATCH_SDS:.0f} sd. Default "
                "initialisation: runs whose duplicated-input columns keep the difference PyTorch's default "
                "initialisation leaves (`artifact weights`).")


def weights_figure(res: FolderResults, w: dict[str, Any]) -> None:
    """Each hidden layer's norm over training, one line per run, the released networks marked."""
    from .figures import PALETTE, plt, save_figure

    fig, axes = plt.subplots(1, len(LAYERS), figsize=(4.0 * len(LAYERS), 3.4), sharex=True)
    colours = {m: PALETTE[i % len(PALETTE)] for i, m in enumerate(w["order"])}
    end = 0.0
    for ax, k in zip(axes, LAYERS, strict=True):
        init = math.sqrt(64 / 3)  # E||W|| of a 64-row layer under U(+-1/sqrt(fan_in)): sqrt(rows / 3)
        for m in w["order"]:
            for i, r in enumerate(w["methods"][m]["runs"].values()):
                steps = [0.0] + [s["step"] / 1e6 for s in r["stages"]]
                norms = [init] + [s["norms"][k] for s in r["stages"]]
                end = max(end, steps[-1])
                ax.plot(steps, norms, "-o", ms=3, lw=1, color=colours[m], alpha=0.8,
                        label=METHOD_NAMES[m] if i == 0 else None)
                c = r["compared"]
                if c["step"] is not None:
                    ax.plot([c["step"] / 1e6], [c["norms"][k]], "x", ms=5, color=colours[m])
        for name, norms in w["released"].items():
            ax.axhline(norms[k], ls="--", lw=1, color="0.3" if name == "tol" else "0.65")
            ax.annotate(f"released {METHOD_NAMES[name]}", (0.01, norms[k]), xycoords=("axes fraction", "data"),
                        fontsize=7, va="bottom", color="0.2" if name == "tol" else "0.5")
        ax.set_title(k)
        ax.set_xlabel("training step (M)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("Frobenius norm")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, 0.9))
    fig.suptitle("Hidden layers' weight norms over training (o: stage ends, from the expected norm of default "
                 "initialisation at 0; x: the network compared); dashed: the authors' released networks", fontsize=9)
    fig.tight_layout()
    save_figure(fig, res.out / "figures", "weight_norms")


def weights_lines(w: dict[str, Any], out: Path) -> list[str]:
    """REPORT.md's section."""
    if not w.get("methods"):
        return []
    lines = ["## What the weights say", "",
             (out / "tables" / "weights.md").read_text().strip(), "",
             "![weight norms](figures/weight_norms.png)", ""]
    matched = [m for m in w["order"] if (w["methods"][m].get("released") or {}).get("matches")]
    tol = [m for m in w["order"] if w["methods"][m]["paper_method"] == "tol"]
    if tol and w["released"]:
        which = ", ".join(METHOD_NAMES[m] for m in matched if m in tol) or "none of this folder's ToL recipes"
        lines += [f"The released ToL's hidden-layer norms lie within {w['match_sds']:.0f} sd of the seeds' mean "
                  f"for: {which}.", ""]
    return lines
