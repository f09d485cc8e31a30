"""`artifact show-episode`: one evaluation episode as a video (GIF or MP4), exactly as the evaluation ran it.

The episode (room, seed, episode) is rerun in its own task of the evaluation (the same batched world,
slot count and worker split; see `safenav_recipes.evaluation.replay`), every step traced, and each step
drawn as the environment's rgb_array render draws it: room, robot, beams, goal tile, the step counter
and, on the last frame, the outcome. A video has one frame per step plus the start.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safenav_artifact.errors import BadInput

# Only argparse at import time: `artifact show-episode --help` answers at once.


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="render one evaluation episode as a GIF or MP4 video", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", metavar="MODEL",
                   help="a checkpoint (.pt), an ONNX actor (.onnx) or one of the authors' networks authors:e2e, "
                        "authors:tol, authors:ft")
    p.add_argument("--room", required=True, help="test room of the episode (e.g. envTest1)")
    p.add_argument("--seed", type=int, required=True, help="evaluation seed of the episode")
    p.add_argument("--episode", type=int, required=True, help="episode index within that seed (from 0)")
    p.add_argument("--out", required=True, help="video file to write: .gif (Pillow) or .mp4 (imageio's ffmpeg)")
    p.add_argument("--eval", metavar="DIR",
                   help="the evaluation folder (summary.json) whose run to reproduce, e.g. results/released/eval/"
                        "authors-tol; MODEL must be one of its checkpoints. Without it the episode runs as "
                        "`artifact evaluate MODEL --workers 1` (the pipeline's evaluation) with the settings below")
    p.add_argument("--seeds", default="0,1,2", help="evaluation seeds of that run (default 0,1,2)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes per room and seed of that run (default 1000)")
    p.add_argument("--num-envs", type=int, default=64, help="room slots of that run (default 64)")
    p.add_argument("--greedy", action="store_true", help="that run took the most likely action")
    p.add_argument("--preset", default="paper", help="preset of an ONNX actor (default paper)")
    p.add_argument("--fps", type=float, default=None, help="frames per second (default: real time, one frame per "
                                                           "control period)")
    p.add_argument("--size", type=int, default=360, help="frame width and height in pixels (default 360)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise BadInput(f"--out must name a .gif or .mp4 file, got {args.out!r}")
    if args.size < 64:
        raise BadInput(f"--size must be at least 64 pixels, got {args.size}")
    if args.fps is not None and not args.fps > 0:
        raise BadInput(f"--fps must be positive, got {args.fps}")
    from safenav.video import write_video
    from safenav_recipes.run_lock import check_out_file

    check_out_file(args.out)
    frames, fps, info = episode_frames(args)
    write_video(frames, out, fps)
    print(f"{out}: {len(frames)} frames ({info['steps']} steps + the start), {info['outcome']}, "
          f"{len(frames) / fps:.1f} s at {fps:g} fps")
    return 0


def _settings(args: argparse.Namespace):
    """(checkpoint paths, config, index of MODEL) of the run the episode belongs to."""
    from safenav_recipes.evaluate import _ints
    from safenav_recipes.evaluation import EvalConfig
    from safenav_recipes.evaluation.policies import check_policy
    from safenav_recipes.evaluation.replay import read_settings

    if args.eval:
        s = read_settings(args.eval)
        want = check_policy(args.model, s.config.onnx_preset).sha256
        for i, p in enumerate(s.paths):
            if args.model in (s.names[i], p) or check_policy(p, s.config.onnx_preset).sha256 == want:
                return list(s.paths), s.config, i
        raise BadInput(f"{args.model} is not one of the checkpoints evaluated in {args.eval}: {list(s.names)}")
    try:
        seeds = _ints(args.seeds)
    except argparse.ArgumentTypeError as e:
        raise BadInput(f"--seeds: {e}") from None
    config = EvalConfig(rooms=(args.room,), seeds=seeds, episodes=args.episodes, greedy=args.greedy,
                        num_envs=args.num_envs, workers=1, onnx_preset=args.preset)
    from safenav_recipes.evaluation.config import check_request

    check_request([args.model], config)
    return [args.model], config, 0


def episode_frames(args: argparse.Namespace):
    """Every frame of the episode, the frame rate and the episode's row (steps, outcome)."""
    import numpy as np

    from safenav.preset import get_preset
    from safenav.render import episode_frame
    from safenav.room import get_room
    from safenav_recipes.evaluation.policies import check_policy
    from safenav_recipes.evaluation.replay import replay
    from safenav_recipes.evaluation.seeding import episode_spawn

    paths, config, pid = _settings(args)
    room = get_room(args.room)
    got = replay(paths, config, args.room, [(pid, args.seed, args.episode)])[(pid, args.seed, args.episode)]
    preset = get_preset(check_policy(paths[pid], config.onnx_preset).preset)
    angles = np.radians(np.asarray(preset.sensor.beam_angles_deg, np.float64))
    goal = episode_spawn(room, args.seed, args.episode).goal
    t = got.trace
    name = Path(args.model).stem if not args.model.startswith("authors:") else args.model
    title = f"{name}  {args.room}  seed {args.seed}  episode {args.episode}"
    last = len(t.poses) - 1
    frames = [episode_frame(room, pose, goal, (angles, beams), preset.sensor.max_range, step, preset.max_steps,
                            got.row["outcome"] if step == last else None, title=title, size_px=args.size)
              for step, (pose, beams) in enumerate(zip(t.poses, t.beams, strict=True))]
    fps = args.fps or 1.0 / preset.control_period
    return frames, fps, got.row


