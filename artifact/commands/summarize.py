"""`artifact summarize [FOLDER ...]`: SUMMARY.md, each claim in each condition of the study.

A condition is one results folder of `artifact reproduce-all` (its tables/claims.json, written by
its report), and the authors' released networks where a folder holds them
(tables/authors_claims.json). The conditions are the folders given, in that order; without any,
every folder under --results made at the paper's budgets (a pipeline check such as `quick` is
left out), by name. A folder whose pipeline has not finished shows what its finished steps can
say. Writes SUMMARY.md, summary.png/.pdf (the claims) and seed_lottery.png/.pdf (every pair of
networks of a method and E2E) into --results; with --readme FILE, also the Results block of that
README (the findings at a glance). `artifact reproduce-all` runs this at its end (SUMMARY.md only).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safenav_artifact.errors import BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="results/SUMMARY.md: every claim in every condition, with its verdict",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="*", metavar="FOLDER",
                   help="results folders, one condition each (default: every folder under --results made at the "
                        "paper's budgets)")
    p.add_argument("--results", default="results", help="where SUMMARY.md goes, and where folders are found "
                                                        "by default (default: results)")
    p.add_argument("--readme", metavar="FILE",
                   help="also rewrite the Results block of this README (the repository's: --readme README.md) with "
                        "the findings at a glance")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.report import write_summary
    from safenav_artifact.report.summary import glance, write_readme_block

    root = Path(args.results)
    if not root.is_dir():
        raise BadInput(f"{root}: no such folder")
    folders = [Path(f) for f in args.folders] or None
    for f in folders or []:
        if not (f / "manifest.json").is_file():
            raise BadInput(f"{f}: not a results folder of artifact reproduce-all (no manifest.json)")
    found = write_summary(root, folders)
    print(f"{root / 'SUMMARY.md'}: {len(found)} condition(s) with results")
    if args.readme:
        readme = Path(args.readme)
        if not readme.is_file():
            raise BadInput(f"--readme {readme}: no such file")
        if not write_readme_block(readme, glance(root, folders)):
            raise BadInput(f"--readme {readme}: it holds no Results block (the two markers of "
                           "safenav_artifact.report.summary.README_START and README_END)")
        print(f"{readme}: Results block rewritten")
    return 0
