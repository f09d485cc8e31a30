"""`artifact reproduce-all`: every table and figure of the paper from pinned seeds.

Trains each of the profile's methods for each of its seeds, evaluates each in its test rooms, verifies each,
then writes tables/, figures/, REPORT.md and manifest.json under --out (default
runs/reproduce/<profile>, a work folder: the committed results/<profile> is the
reference and is not written). --profile names a built-in profile or a profile
file (FILE.toml: a study of your own; see docs/extending.md).

Steps are cached in the output folder: a rerun skips finished steps, an
interrupted run resumes. A step's key covers its configuration and the content of
every data file it reads (curriculum, rooms, property file, robot files, the
authors' networks), so a changed setting or file reruns exactly the steps that
read it and those after them; --plan says which and why, running nothing. Steps
recorded before keys covered files are kept while the shipped files they read
are as they were then, and rerun when one of them has changed.

Code is not part of a key, so that a change that keeps every result does not
recompute days of training: steps made by another code version are reused, and
the command says so before it runs (how many, which version, which code files
differ when git can tell). --rerun-changed-code computes them again.

At the end the outputs are compared with the reference (default results/<profile>,
when present) as `artifact compare` does: weights, episodes, verification results
and tables, each byte-identical, equal within the tolerance, or different. The
exit code is 1 when something differs beyond the tolerance; on another CPU type
than the reference's, where floats round differently, only when a table does and
a claim's effect then moves beyond the spread over training seeds or changes its
verdict (the statistical verdict, `artifact compare --help`; --exact: anything).
To refresh the committed results, pass --out results/<profile>.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import sys
import time
from pathlib import Path

from safenav_artifact.errors import EXIT_FAILED, BadInput


def add_parser(sub, name: str) -> None:
    from safenav_artifact.profiles import PROFILES  # torch-free: --help stays fast

    p = sub.add_parser(name, help="run the whole pipeline: train, evaluate, verify, report", description=__doc__)
    listed = "; ".join(f"{key} ({p.description})" if p.description else key for key, p in PROFILES.items())
    p.add_argument("--profile", default="paper", metavar="PROFILE",
                   help=f"a built-in profile or a profile file FILE.toml (default: paper): {listed}".replace("%", "%%"))
    p.add_argument("--jobs", type=int, default=2, help="steps run at once (default: 2, this machine's cores)")
    p.add_argument("--out", default=None,
                   help="output folder (default: runs/reproduce/<profile>; results/<profile> refreshes the reference)")
    p.add_argument("--reference", default=None,
                   help="results folder to compare the outputs with (default: results/<profile>, when present)")
    p.add_argument("--no-compare", action="store_true", help="do not compare the outputs with a reference")
    p.add_argument("--exact", action="store_true",
                   help="reproduced only when every file matches the reference, also on another CPU type "
                        "(default: there, matching tables or the statistical verdict suffice; see "
                        "`artifact compare --help`)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local processes, or Ray tasks for training/evaluation/verification (RAY_ADDRESS)")
    p.add_argument("--plan", "--dry-run", dest="plan", action="store_true",
                   help="list every step: whether it would run and why, and which were made by other code; run nothing")
    p.add_argument("--rerun-changed-code", action="store_true",
                   help="also compute again the steps whose records another code version (or another numerics pin) made (default: reuse them "
                        "and say so)")
    p.add_argument("--json", action="store_true", help="print the final manifest and the comparison as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.profiles import get_profile
    from safenav_recipes.run_lock import check_out_folder, hold_folder

    profile = get_profile(args.profile)
    if args.jobs < 1:
        raise BadInput(f"--jobs must be at least 1, got {args.jobs}")
    out = check_out_folder(Path(args.out or Path("runs") / "reproduce" / profile.name))
    reference = _reference(args, profile.name, out)
    # One pipeline per folder; its training steps lock their own run folders below it.
    with contextlib.nullcontext() if args.plan else hold_folder(out):
        return _run(args, profile, out, reference)


def _run(args: argparse.Namespace, profile, out: Path, reference: Path | None) -> int:
    from safenav_artifact.code_version import code_version, short_version
    from safenav_artifact.layout import ResultsDir
    from safenav_artifact.numerics import machine
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.steps import build_steps
    from safenav_recipes.atomic import write_json
    from safenav_recipes.records import SCHEMA

    manifest_path = ResultsDir(out).manifest
    _check_held_results(out, manifest_path, profile.name)
    pipeline = Pipeline(build_steps(profile), out)
    plan = pipeline.plan(args.rerun_changed_code)
    pending = [p.id for p in plan if p.run]
    other = _other_code(plan, args.rerun_changed_code)
    if args.plan:
        other += _other_numerics(pipeline, plan)
        for p in plan:
            mark = f"  ({p.reason})" if p.run else (f"  (made by {short_version(p.other_code)})" if p.other_code else "")
            print(f"{'run ' if p.run else 'skip'}  {p.id}{mark}")
        for line in other:
            print(line)
        return 0
    other += _other_numerics(pipeline, plan)
    for line in other:
        print(line, file=sys.stderr, flush=True)
    print(f"{len(pending)} of {len(pipeline.steps)} steps to run under {out} ({args.executor}, {args.jobs} jobs)",
          file=sys.stderr, flush=True)
    if not pending:
        print(f"every step is already done in {out}; remove it or pick another --out to compute them again",
              file=sys.stderr, flush=True)

    started = time.time()
    manifest = {"schema": SCHEMA, "profile": profile.as_dict(), "code_version": code_version(), "machine": machine(),
                "status": "incomplete", "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_json(manifest_path, manifest)
    keep_study_files(profile, ResultsDir(out))
    records = _run_steps(args, pipeline, pending)
    if records is None:
        return EXIT_FAILED
    manifest.update({
        "status": "complete", "wall_s_this_run": round(time.time() - started, 1),
        "step_keys": {sid: rec["key"] for sid, rec in records.items()},  # the records held, old or new
        "step_seconds": {sid: rec["seconds"] for sid, rec in records.items()},
        "total_step_seconds": round(sum(rec["seconds"] for rec in records.values()), 1),
        "seeds": {"train": list(profile.train_seeds), "eval": list(profile.eval_seeds)},
        "code_versions": sorted({rec["code_version"] for rec in records.values()}),
        "steps_by_other_code": _count_other(plan),
    })
    write_json(manifest_path, manifest)
    # The report reads the manifest's step times; regenerate it now that they are final.
    from safenav_artifact.report import write_report

    write_report(out, profile.as_dict())
    comparison = None
    if reference is not None:
        from safenav_artifact.compare import compare_folders

        print(f"comparing {out} with the reference {reference}", file=sys.stderr, flush=True)
        comparison = compare_folders(reference, out, exact=args.exact)
    _print_outcome(args, profile.name, out, manifest, comparison)
    if other:
        reused = sum(_count_other(plan).values())
        print(f"note: {reused} of the {len(pipeline.steps)} steps' results were made by other code than this "
              "(listed before the run); --rerun-changed-code computes them again", file=sys.stderr)
    return 0 if comparison is None or comparison.ok else EXIT_FAILED


def _other_numerics(pipeline, plan) -> list[str]:
    """A line saying how many reused steps were made under another float-kernel pin than this process's."""
    from safenav_artifact.numerics import numerics_state, record_pin

    now = numerics_state()["pin"]
    pins = [record_pin(pipeline.record(p.id)) for p in plan if not p.run and pipeline.record(p.id)]
    n = sum(pin != now for pin in pins)
    if not n:
        return []
    return [f"{n} of {len(plan)} steps were made under other numerics than this process's ({now or 'no pin'}): "
            "their numbers round differently from what this machine computes now; --rerun-changed-code computes "
            "them again (docs/numerics.md)"]


def _count_other(plan) -> dict[str, int]:
    """Code version -> how many reused steps it made (those made by the code here not counted)."""
    counts: dict[str, int] = {}
    for p in plan:
        if p.other_code is not None and not p.run:
            counts[p.other_code] = counts.get(p.other_code, 0) + 1
    return counts


def _other_code(plan, rerun: bool) -> list[str]:
    """Lines saying which finished steps other code made, and which of the code's files differ."""
    from safenav_artifact.code_version import code_difference, code_version, describe_files, short_version

    counts: dict[str, int] = {}
    for p in plan:
        if p.other_code is not None:
            counts[p.other_code] = counts.get(p.other_code, 0) + 1
    if not counts:
        return []
    what = "computed again (--rerun-changed-code)" if rerun else \
        "reused as they are (--rerun-changed-code computes them again)"
    lines = [f"{sum(counts.values())} of {len(plan)} steps were made by other code than this "
             f"({short_version(code_version())}); they are {what}:"]
    for version, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        diff = code_difference(version)
        files = f"code files that differ: {describe_files(diff['files'])}" if diff["files"] is not None else ""
        note = "; ".join(x for x in (files, diff["note"]) if x)
        lines.append(f"  {n} step{'s' if n != 1 else ''} by {short_version(version)}: {note}")
    return lines


def keep_study_files(profile, layout) -> None:
    """Copy the study's own files into the folder's study/ (atomically, file by file), so that its report,
    replays and videos find them later; the step records key them by content, so a copy is the file it read."""
    import shutil

    from safenav_recipes.atomic import atomic_path

    for kind, name, path in profile.files:
        dest = layout.study_file(kind, name)
        sources = ([(dest / f.relative_to(path), f) for f in sorted(Path(path).rglob("*"))
                    if f.is_file() and "__pycache__" not in f.parts] if kind == "robot" else [(dest, Path(path))])
        for target, src in sources:
            if target.is_file() and target.read_bytes() == src.read_bytes():
                continue
            with atomic_path(target) as tmp:
                shutil.copyfile(src, tmp)


def _check_held_results(out: Path, manifest_path: Path, profile: str) -> None:
    """Refuse an output folder that holds another profile's results, a damaged manifest or stray files."""
    from safenav_recipes.run_lock import LOCK_NAME

    if manifest_path.exists():
        try:
            held = json.loads(manifest_path.read_text())
            held = held.get("profile", {}) if isinstance(held, dict) else None
        except (json.JSONDecodeError, UnicodeDecodeError):
            held = None
        if not isinstance(held, dict):
            raise BadInput(f"{manifest_path} is damaged (not a manifest of this pipeline); "
                           "pick another --out, or remove the folder to start over")
        if held.get("name") != profile:
            raise BadInput(f"{out} holds results of profile {held.get('name')!r}, not {profile!r}; "
                           "pick another --out")
    elif out.exists() and any(p.name != LOCK_NAME for p in out.iterdir()):
        raise BadInput(f"{out} is not empty and holds no manifest.json of this pipeline; pick another --out")


def _run_steps(args: argparse.Namespace, pipeline, pending) -> dict | None:
    """Run the pending steps with a progress bar; the step records, or None when a step failed or the disk filled."""
    from tqdm import tqdm

    from safenav_artifact.pipeline import StepFailed

    bar = tqdm(total=len(pipeline.steps), initial=len(pipeline.steps) - len(pending), unit="step",
               disable=None, file=sys.stderr)

    def progress(sid: str, what: str) -> None:
        if what != "start":
            bar.update(1)
        bar.write(f"{sid}: {what}")

    try:
        records = pipeline.run(jobs=args.jobs, executor=args.executor, progress=progress,
                               rerun_changed_code=args.rerun_changed_code)
    except StepFailed as e:
        bar.close()
        print(f"error: {e}\n{e.details}", file=sys.stderr)
        if "No space left" in e.details or "ENOSPC" in e.details:
            print("error: the disk is full; finished steps are kept, free space and rerun", file=sys.stderr)
        return None
    except OSError as e:
        bar.close()
        if e.errno == errno.ENOSPC:
            print("error: the disk is full; finished steps are kept, free space and rerun", file=sys.stderr)
            return None
        raise
    bar.close()
    return records


def _print_outcome(args: argparse.Namespace, profile: str, out: Path, manifest: dict, comparison) -> None:
    """The final manifest and comparison (JSON), or where the report is and how the outputs compare."""
    if args.json:
        print(json.dumps({**manifest, "comparison": comparison and comparison.as_dict()}, sort_keys=True))
        return
    print(f"done: {out}/REPORT.md")
    from safenav_artifact.compare import format_comparison
    from safenav_artifact.tracking import sync_hint

    hint = sync_hint(out)
    if hint:
        print(hint, file=sys.stderr)
    if comparison is not None:
        print(format_comparison(comparison))
    elif not args.no_compare:
        print(f"not compared: {_no_reference(args, profile, out)}")


def _reference(args: argparse.Namespace, profile: str, out: Path) -> Path | None:
    """The folder to compare with, checked before anything runs; None when there is none to compare."""
    from safenav_artifact.compare import check_results_folder

    if args.no_compare:
        return None
    if args.reference is None:
        ref = Path("results") / profile
        if not (ref / "manifest.json").exists() or _same(ref, out):
            return None
    else:
        ref = Path(args.reference)
        if _same(ref, out):
            raise BadInput(f"--reference {ref} is the output folder; compare with another folder or pass --no-compare")
    held = check_results_folder(ref, "reference")["profile"]["name"]
    if held != profile:
        raise BadInput(f"reference {ref} holds results of profile {held!r}, not {profile!r}; pick another --reference")
    return ref


def _no_reference(args: argparse.Namespace, profile: str, out: Path) -> str:
    ref = Path("results") / profile
    if _same(ref, out):
        return f"the output folder {out} is the reference results/{profile}"
    return f"no reference results folder {ref} here (--reference DIR names one)"


def _same(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve()
