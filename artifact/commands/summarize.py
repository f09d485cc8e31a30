"""`artifact summarize [FOLDER ...]`: SUMMARY.md, each claim in each condition of the study.

A condition is one results folder of `artifact reproduce-all` (its tables/claims.json, written by
its report), and the authors' released networks where a folder holds them
(tables/authors_claims.json). The conditions are the folders given, in that order; without any,
every folder under --results made at the paper's budgets (a pipeline check such as `quick` is
left out), by name. A folder whose pipeline has not finished shows what its finished steps can
say. Writes SUMMARY.md, summary.png/.pdf (the claims) and seed_lottery.png/.pdf (every pair of
networks of a method and E2E) into --results, and rewrites the Results block of README.md (here, or
--readme FILE) with the findings at a glance, where the file holds that block. `artifact reproduce-all`
runs this at its end (SUMMARY.md only).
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
    p.add_argument("--readme", default="README.md", metavar="FILE",
                   help="the README whose Results block is rewritten, where it has one (default: README.md); "
                        "--readme '' leaves every README alone")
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
    readme = Path(args.readme) if args.readme else None
    if readme is not None and readme.is_file() and write_readme_block(readme, glance(root, folders)):
        print(f"{readme}: Results block rewritten")
    return 0
