"""Tables 1 and 2 of the paper, recomputed, written as CSV, Markdown and LaTeX (booktabs)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from safenav_recipes.atomic import write_text

from ..paper_numbers import METHOD_NAMES, TABLE1, TABLE2
from .data import FolderResults

PROPERTIES = ("Theta0", "Theta1", "Theta2", "Theta3", "Theta4")

TABLE1_CAPTION = ("Table 1: collision-rate gain over E2E in percentage points (pp): E2E's collision rate minus "
                  "the method's, averaged over the 3 training seeds; positive = fewer collisions than E2E. "
                  "The paper's value in brackets. \"Tot avg gain\" averages all six rooms, finalEnv included, "
                  "as the paper's table does; the claims use the five unseen rooms only.")
TABLE2_CAPTION = ("Table 2: violation rate (%) over the paper's input box: the statistical estimate, "
                  "mean ± standard deviation over the best models x training seeds (n networks per cell), "
                  "and the paper's value (ProVe) in brackets.")


def write_table(folder: Path, name: str, header: list[str], rows: list[list[str]], caption: str) -> None:
    """One table as name.csv, name.md (caption, blank line, table) and name.tex."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *rows])
    write_text(folder / f"{name}.csv", buf.getvalue())
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    write_text(folder / f"{name}.md", f"{caption}\n\n" + "\n".join(md) + "\n")
    esc = [[c.replace("%", r"\%").replace("±", r"$\pm$").replace("_", r"\_") for c in r] for r in [header, *rows]]
    tex = [r"\begin{table}[h]", r"\centering", r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}", r"\toprule",
           " & ".join(esc[0]) + r" \\", r"\midrule", *[" & ".join(r) + r" \\" for r in esc[1:]], r"\bottomrule",
           r"\end{tabular}", rf"\caption{{{caption.replace('%', chr(92) + '%')}}}", r"\end{table}"]
    write_text(folder / f"{name}.tex", "\n".join(tex) + "\n")


def table1(res: FolderResults) -> dict[str, dict[str, float]]:
    """Gain in pp per method (not E2E) and room, plus "average" over all rooms; writes the table."""
    gains: dict[str, dict[str, float]] = {}
    rows = []
    for m in [m for m in res.methods if m != "e2e"]:
        g = {r: float(100 * (res.per_seed("collision_rate", "e2e", r).mean()
                            - res.per_seed("collision_rate", m, r).mean())) for r in res.rooms}
        g["average"] = float(np.mean([g[r] for r in res.rooms]))
        gains[m] = g
        rows.append([METHOD_NAMES[m]] + [f"{g[r]:.1f} ({TABLE1[m][r]:.1f})" for r in res.rooms]
                    + [f"{g['average']:.1f} ({TABLE1[m]['average']:.1f})"])
    write_table(res.out / "tables", "table1_collision_gain", ["Method", *res.rooms, "Tot avg gain"], rows,
                TABLE1_CAPTION)
    return gains


def table2(res: FolderResults) -> dict[str, dict[str, Any]]:
    """Violation rate (%) per method and property over the best models x seeds; writes the table."""
    t2: dict[str, dict[str, Any]] = {}
    for m in res.methods:
        t2[m] = {}
        for p in PROPERTIES:
            est = 100 * np.array([r["estimate"] for run in res.runs(m) for r in res.verify[run] if r["property"] == p])
            t2[m][p] = {"mean": float(est.mean()), "std": float(est.std(ddof=1)) if len(est) > 1 else 0.0,
                        "n": len(est)}
        t2[m]["mean"] = {"mean": float(np.mean([t2[m][p]["mean"] for p in PROPERTIES]))}
    shown = [m for m in ("tol", "e2e", "ft") if m in res.methods]
    rows = [[p] + [f"{t2[m][p]['mean']:.2f} ± {t2[m][p]['std']:.2f} ({TABLE2[m][p][0]:.1f} ± {TABLE2[m][p][1]:.1f})"
                   for m in shown] for p in PROPERTIES]
    rows.append(["Mean"] + [f"{t2[m]['mean']['mean']:.2f} ({TABLE2[m]['mean'][0]:.2f})" for m in shown])
    n = t2[shown[0]][PROPERTIES[0]]["n"] if shown else 0
    write_table(res.out / "tables", "table2_violation_rate", ["Property", *[METHOD_NAMES[m] for m in shown]], rows,
                TABLE2_CAPTION.replace("(n networks per cell)", f"({n} networks per cell)"))
    return t2
