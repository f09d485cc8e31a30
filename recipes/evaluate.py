"""Evaluate checkpoints the way the paper tests them: `python -m safenav_recipes.evaluate CKPT ... --out DIR`.

A thin script over `safenav_recipes.evaluation`; `artifact evaluate` shares its arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

# Only the light protocol constants at import time: `artifact evaluate --help` builds these
# options, and the evaluation itself (torch, the simulator) is imported where it runs.
from .protocol import TEST_ROOMS

if TYPE_CHECKING:
    from .evaluation import EvalConfig, EvalResult


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The evaluation options, shared by this script and `artifact evaluate`."""
    p.add_argument("checkpoints", nargs="*", metavar="CHECKPOINT",
                   help="safenav checkpoints (.pt), ONNX actors (.onnx, any batch dimension), or the authors' "
                        "released networks authors:e2e, authors:tol, authors:ft (released preset)")
    p.add_argument("--rooms", type=_names, default=TEST_ROOMS,
                   help=f"comma-separated rooms or room files (default: {','.join(TEST_ROOMS)})")
    p.add_argument("--seeds", type=_ints, default=(0, 1, 2), help="comma-separated evaluation seeds (default 0,1,2)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes per room and seed (default 1000)")
    p.add_argument("--greedy", action="store_true", help="take the most likely action (default: sample, as the authors)")
    p.add_argument("--workers", type=int, default=0, help="worker processes (default 0 = automatic)")
    p.add_argument("--num-envs", type=int, default=64, help="room slots stepped together (default 64)")
    p.add_argument("--preset", default="paper", help="preset of ONNX actors (default paper)")
    p.add_argument("--out", help="output folder: episodes.parquet, summary.csv, summary.json (required with checkpoints)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    fix = p.add_argument_group("bringing earlier evaluation files up to date (instead of CHECKPOINT and --out)")
    fix.add_argument("--recompute-paths", metavar="FOLDER",
                     help="recompute every episode's shortest path, deviation and the summaries' deviations from the "
                          "stored starts and goals, without simulating (FOLDER: an evaluation folder or a results "
                          "folder, every eval/*/)")
    fix.add_argument("--final-poses-for", metavar="FOLDER",
                     help="record the final pose of every episode by running the evaluations of FOLDER again with "
                          "their own settings; a folder that has them is skipped, so an interrupted run resumes")
    fix.add_argument("--jobs", type=int, default=1, help="evaluation folders filled at once (default 1; one core each)")


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    from .evaluation import EvalConfig

    return EvalConfig(rooms=tuple(args.rooms), seeds=tuple(args.seeds), episodes=args.episodes,
                      greedy=args.greedy, num_envs=args.num_envs, workers=args.workers,
                      onnx_preset=args.preset)


def run_from_args(args: argparse.Namespace) -> EvalResult | None:
    """Evaluate, write the result files, print the summary (or bring earlier files up to date); input errors
    propagate."""
    from .evaluation import EvaluationError, evaluate, write_results
    from .run_lock import OutFolderError, check_out_folder

    fixing = [o for o, v in (("--recompute-paths", args.recompute_paths), ("--final-poses-for", args.final_poses_for))
              if v]
    if fixing:
        if args.checkpoints or args.out or len(fixing) > 1:
            raise EvaluationError(f"{fixing[0]} takes no CHECKPOINT, no --out and no other such option")
        _update_folders(args)
        return None
    if not args.checkpoints:
        raise EvaluationError("no checkpoints given")
    if not args.out:
        raise EvaluationError("--out is required: the folder for episodes.parquet, summary.csv and summary.json")
    try:
        check_out_folder(args.out)  # before the episodes run, not when their results are written
    except OutFolderError as e:
        raise EvaluationError(str(e)) from None
    config = config_from_args(args)
    total = len(args.checkpoints) * len(config.rooms) * len(config.seeds) * config.episodes
    bar = None

    def progress(n: int) -> None:
        nonlocal bar
        if bar is None:  # opened on the first finished episode, so bad input prints no empty bar
            from tqdm import tqdm

            bar = tqdm(total=total, unit="ep", desc="evaluate", file=sys.stderr, dynamic_ncols=True)
        bar.update(n)

    try:
        result = evaluate(args.checkpoints, config, progress=None if args.no_progress else progress)
    finally:
        if bar is not None:
            bar.close()
    paths = write_results(result, args.out)
    if args.json:
        print(json.dumps(json.loads(paths["summary_json"].read_text()), indent=2, sort_keys=True))
    else:
        _print_table(result)
        print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return result


def _update_folders(args: argparse.Namespace) -> None:
    """--recompute-paths / --final-poses-for: each evaluation folder in turn (or --jobs at once)."""
    from .evaluation import EvaluationError
    from .evaluation.replay import eval_folders, fill_final_poses, recompute_shortest_paths

    if args.jobs < 1:
        raise EvaluationError(f"--jobs must be at least 1, got {args.jobs}")
    folders = eval_folders(args.recompute_paths or args.final_poses_for)
    work = recompute_shortest_paths if args.recompute_paths else fill_final_poses
    if args.final_poses_for:
        from .evaluation.replay import read_settings

        for f in folders:  # every checkpoint found before anything runs
            read_settings(f)
    if args.jobs == 1 or len(folders) == 1:
        done = (work(f) for f in folders)
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(min(args.jobs, len(folders)))  # SAPIEN scenes do not survive fork
        done = pool.imap(work, folders)
    for r in done:
        print(json.dumps(r) if args.json else _update_line(r), flush=True)


def _update_line(r: dict) -> str:
    if "paths_changed" in r:
        moved = "; ".join(f"{m['room']} {m['before']:.4f} -> {m['after']:.4f} (n {m['n_before']} -> {m['n_after']})"
                          for m in r["rows_moved"])
        return (f"{r['folder']}: {r['paths_changed']} of {r['episodes']} shortest paths changed, "
                f"{r['infinite_before']} infinite before, {r['infinite_after']} after; deviation means: "
                + (moved or "unchanged"))
    if not r["filled"]:
        return f"{r['folder']}: has final poses already ({r['episodes']} episodes)"
    return (f"{r['folder']}: final poses of {r['episodes']} episodes recorded in {r['seconds']:.0f} s "
            f"({r['bit_identical']} bit-identical reruns, {r['same_episode']} the same episode within "
            f"rounding, {r['diverged_without_pose']} diverged: no pose)")


def _print_table(result: EvalResult) -> None:
    _print_rows(result)
    missing = sum(int(r.get("deviation_missing", 0)) for r in result.summary)
    if missing:
        print(f"note: {missing} successful episode(s) have no finite shortest path, so no deviation; "
              "the deviation means leave them out (summary column deviation_missing)")


def _print_rows(result: EvalResult) -> None:
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    def ci(r, key):
        m, lo, hi = r[f"{key}_rate"], r[f"{key}_ci_low"], r[f"{key}_ci_high"]
        return f"{m:.3f} [{lo:.3f}, {hi:.3f}]"

    # Plain Text cells (a path is not markup) that fold rather than end in an ellipsis: the
    # checkpoint path is what tells the rows apart. A file or a pipe gets the table's full
    # width, one line per row; on a terminal too narrow for the paths, the rows name each
    # checkpoint by number and the paths are listed, whole, under the table.
    paths = list(dict.fromkeys(r["checkpoint"] for r in result.summary))

    def table(label, first: str = "checkpoint") -> Table:
        t = Table(title=f"evaluation ({result.meta['action_selection']} actions, seeds {result.meta['seeds']})")
        for col in (first, "room", "obstacles m2", "min gap m", "n", "success", "collision", "timeout",
                    "deviation"):
            t.add_column(col, overflow="fold",
                         justify="right" if col in ("obstacles m2", "min gap m", "n") else "left")
        for r in result.summary:
            dev = r["deviation_mean"]
            dev_text = "-" if dev != dev else f"{dev:.3f} [{r['deviation_ci_low']:.3f}, {r['deviation_ci_high']:.3f}]"
            t.add_row(*map(Text, (label(r["checkpoint"]), r["room"], f"{r['obstacle_area_m2']:.1f}",
                                  f"{r['min_gap_m']:.3f}", str(r["episodes"]), ci(r, "success"), ci(r, "collision"),
                                  ci(r, "timeout"), dev_text)))
        return t

    full = table(str)
    natural = Console(width=1000).measure(full).maximum
    if not sys.stdout.isatty():
        Console(width=max(80, natural)).print(full)
        return
    console = Console()
    if natural <= console.width:
        console.print(full)
        return
    console.print(table(lambda path: f"#{paths.index(path) + 1}", "#"))
    for k, path in enumerate(paths, 1):
        console.print(Text(f"#{k}  {path}"), overflow="fold")


def main(argv: list[str] | None = None) -> int:
    from safenav.errors import InputError

    parser = argparse.ArgumentParser(description=__doc__)
    add_arguments(parser)
    try:
        run_from_args(parser.parse_args(argv))
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
