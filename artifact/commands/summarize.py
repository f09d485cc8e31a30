"""`artifact summarize`: results/SUMMARY.md and summary.png, each claim in each condition of the study.

Reads tables/claims.json of every condition's results folder (the paper preset per metre,
per normalised distance, the released world, the authors' learner, and the authors'
networks in the released world); a folder that is not there shows "not run". The
reports of the folders write those files; `artifact reproduce-all` runs this at its end.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safenav_artifact.errors import BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="results/SUMMARY.md: every claim in every condition, with its verdict",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", default="results", help="the folder holding the conditions' results folders")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.report import write_summary

    root = Path(args.results)
    if not root.is_dir():
        raise BadInput(f"{root}: no such folder")
    found = write_summary(root)
    print(f"{root / 'SUMMARY.md'}: {len(found)} condition(s) with results")
    return 0
