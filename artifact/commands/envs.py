"""`artifact envs {list,check,show,stats}`: the rooms as environments."""

from __future__ import annotations

import argparse
import json
import sys

from safenav_artifact.errors import BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="list, check, draw and measure the rooms", description=__doc__)
    esub = p.add_subparsers(dest="envs_command", metavar="ACTION", required=True)

    q = esub.add_parser("list", help="print the Gymnasium ids of the rooms")
    q.add_argument("--preset", default="paper",
                   help="the preset whose ids are listed, or 'all' (default: paper; each preset has its own ids)")
    q.add_argument("--json", action="store_true", help="print JSON: id -> room")
    q.set_defaults(func=_list)

    q = esub.add_parser("check", help="run gymnasium's check_env and torchrl's check_env_specs on every room")
    q.add_argument("--preset", default="paper", help="preset to check (default: paper)")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=_check)

    q = esub.add_parser("show", help="draw a room from above as a PNG: robot, goal, lidar beams, scale",
                        description="Draw a room from above as a PNG, as the environment's "
                                    "render_mode=\"rgb_array\" does: walls, obstacles, the goal tile, the robot "
                                    "at a seeded spawn, the beams of its lidar scan, a scale bar and the room's name.")
    q.add_argument("room", help="room name (e.g. finalEnv) or path to a room file")
    q.add_argument("--out", required=True, help="PNG file to write")
    q.add_argument("--seed", type=int, default=0, help="seed of the robot and goal drawn into the picture")
    q.add_argument("--preset", default="paper", help="preset whose lidar beams are drawn (default: paper)")
    q.set_defaults(func=_show)

    q = esub.add_parser("stats", help="obstacle area and minimum gap of every room (the paper's difficulty)")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=_stats)


def _list(args: argparse.Namespace) -> int:
    import safenav
    from safenav.preset import PRESETS

    if args.preset != "all" and args.preset not in PRESETS:
        raise BadInput(f"--preset {args.preset!r}: not a shipped preset; known: {sorted(PRESETS)} or 'all'")
    ids = {gid: room for gid, room in safenav.GYM_IDS.items()
           if args.preset == "all" or safenav.PRESET_OF[gid] == args.preset}
    if args.json:
        print(json.dumps(ids))
    else:
        for gid, room in ids.items():
            print(f"{gid:<36} {room:<10} {safenav.PRESET_OF[gid]}")
    return 0


def _check(args: argparse.Namespace) -> int:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from torchrl.envs.utils import check_env_specs

    import safenav
    from safenav.torchrl_env import SafeNavBatchEnv

    results = {}
    from safenav.preset import get_preset

    get_preset(args.preset)  # an unknown preset: exit 2, naming the known ones
    for gid, room in safenav.GYM_IDS.items():
        if safenav.PRESET_OF[gid] != args.preset:
            continue
        errors = []
        try:
            check_env(gym.make(gid).unwrapped, skip_render_check=True)
        except Exception as e:  # report every failing room, not only the first
            errors.append(f"gymnasium: {type(e).__name__}: {e}")
        try:
            check_env_specs(SafeNavBatchEnv(room, num_envs=4, preset=args.preset), seed=0)
        except Exception as e:
            errors.append(f"torchrl: {type(e).__name__}: {e}")
        results[gid] = errors
        if not args.json:
            print(f"{gid:<36} {'ok' if not errors else 'FAILED: ' + '; '.join(errors)}", flush=True)
    if args.json:
        print(json.dumps({k: {"ok": not v, "errors": v} for k, v in results.items()}))
    return 0 if all(not v for v in results.values()) else 1


def _show(args: argparse.Namespace) -> int:
    import matplotlib.image
    import numpy as np

    from safenav.gym_env import SafeNavEnv
    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav.spawn import draw_spawn
    from safenav_recipes.atomic import atomic_path
    from safenav_recipes.run_lock import check_out_file

    room = get_room(args.room)
    if not args.out.lower().endswith(".png"):
        raise BadInput(f"--out must name a .png file, got {args.out!r}")
    preset = get_preset(args.preset)
    check_out_file(args.out)
    # The picture is the environment's own render(), so it shows what rgb_array frames show.
    spawn = draw_spawn(room, np.random.default_rng(args.seed))
    env = SafeNavEnv(room, preset=preset, render_mode="rgb_array")
    env.reset(seed=args.seed, options={"spawn": spawn})
    image = env.render()
    env.close()
    with atomic_path(args.out) as tmp:
        matplotlib.image.imsave(tmp, image, format="png")
    print(args.out)
    return 0


_STATS_DIGITS = {"obstacle_area_m2": 2, "obstacle_share": 4, "min_gap_m": 3, "min_cluster_gap_m": 3}
"""Decimals each difficulty metric is printed with."""


def _stats(args: argparse.Namespace) -> int:
    from safenav.room import get_room, room_names

    rows = []
    for name in room_names():
        r = get_room(name)
        rows.append({"room": name, "role": r.role, "obstacles": len(r.boxes) + len(r.spheres),
                     **{k: round(v, _STATS_DIGITS[k]) for k, v in r.difficulty().items()}})
    if args.json:
        print(json.dumps(rows))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="Room difficulty (obstacle footprint area; minimum distance between obstacles)")
    for col in ("room", "role", "obstacles", "area m2", "share", "min gap m", "min gap between clusters m"):
        table.add_column(col, justify="left" if col in ("room", "role") else "right")
    for r in rows:
        table.add_row(r["room"], r["role"], str(r["obstacles"]), f"{r['obstacle_area_m2']:.1f}",
                      f"{100 * r['obstacle_share']:.1f} %", f"{r['min_gap_m']:.3f}", f"{r['min_cluster_gap_m']:.3f}")
    Console(file=sys.stdout).print(table)
    return 0
