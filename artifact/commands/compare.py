"""`artifact compare REFERENCE CANDIDATE`: do two results folders of one profile hold the same results?

Every weight, episode table, verification result, table and figure of the
reference is set beside the candidate's: byte-identical, equal (the content, once
the paths and times that files record are left out; numbers within the stated
tolerance), or different, with the file, row or key, column and both values.
Figures are compared by bytes and reported, they do not fail the comparison.
Not compared: steps/ and manifest.json (times, machine, code version).

The verdict (docs/reproducing.md, "How the verdict is decided", lists its
rules in the order they are tried; --json names the one that decided):

  REPRODUCED (exit 0): every weight, training, episode, evaluation,
  verification and table file matches (byte-identical, or equal once paths and
  times are left out, numbers within the tolerance).

  REPRODUCED IN ITS TABLES (exit 0): the folders were made on different CPU
  types (each manifest records its CPU's model and vector features; a
  reference that records none counts as another), where floats round
  differently, and every table matches; the differing weights and episodes
  are listed.

  REPRODUCED STATISTICALLY (exit 0): on another CPU type (or one the
  reference does not record) the tables differ too, as they do once
  trainings diverge, no file is missing, and every claim passes: the difference
  between the two folders' effects (C0..C5 of the trained runs, C2 and C3 of
  the authors' networks) is tested against the spread over training seeds
  with Welch's t test over the per-seed values of both folders (each method
  with its own variance, Welch-Satterthwaite degrees of freedom; the same
  method as the claims' intervals), two-sided, at a family-wise level of 5 %
  (Bonferroni: each of the k tests at 0.05 / k), and the claim's verdict is
  the reference's. Networks compared over episodes (the authors' networks, or
  one training seed per method) are tested over the per-episode differences;
  a claim with no spread over seeds to test (one training seed per method)
  fails. Table 1's gains and Table 2's rates get the same test, printed as
  standardised differences t with the largest named; cells beyond 0.05 / the
  number of cells are listed in the verdict but do not decide it.

  NOT REPRODUCED (exit 1): a file is missing; a claim fails the test or
  changes its verdict (named, with both values); the tables differ although
  the files they are computed from match (another report); on the
  reference's CPU type (where the same seeds give the same bits) anything
  differs; or, with --exact, any weight, episode or number differs.

Exit code 2: bad input (a folder that is missing or is not a results folder
of `artifact reproduce-all`, or folders of two profiles).
"""

from __future__ import annotations

import argparse
import json

from safenav_artifact.errors import EXIT_FAILED, BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="compare two results folders: weights, episodes, numbers, tables, figures",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("reference", help="the results folder to compare with, e.g. results/quick")
    p.add_argument("candidate", help="the results folder to check, e.g. runs/reproduce/quick")
    p.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance for numbers (default: 1e-9)")
    p.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance for numbers (default: 1e-12)")
    p.add_argument("--all", action="store_true", help="list every file that is not byte-identical")
    p.add_argument("--exact", action="store_true",
                   help="reproduced only when every file matches, on any CPU type (default: matching tables on "
                        "another CPU type, or the statistical verdict, suffice)")
    p.add_argument("--json", action="store_true", help="print the whole comparison as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.compare import Tolerance, compare_folders, format_comparison

    for name in ("rtol", "atol"):
        value = getattr(args, name)
        if not value >= 0:  # also refuses NaN
            raise BadInput(f"--{name} must be a number >= 0, got {value}")
    cmp = compare_folders(args.reference, args.candidate, Tolerance(rtol=args.rtol, atol=args.atol), exact=args.exact)
    if args.json:
        print(json.dumps(cmp.as_dict(), sort_keys=True))
    else:
        print(format_comparison(cmp, listed=10**9 if args.all else 10))
    return 0 if cmp.ok else EXIT_FAILED
