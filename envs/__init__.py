"""safenav: the eight rooms of the paper as SAPIEN environments (Gymnasium and TorchRL).

Importing this package registers the Gymnasium ids, so from a fresh interpreter:

    import gymnasium as gym
    env = gym.make("safenav:SafeNav/FinalEnv-v0")          # the paper preset
    env = gym.make("safenav:SafeNav/FinalEnvReleased-v0")  # the authors' build
    envs = gym.make_vec("safenav:SafeNav/FinalEnv-v0", num_envs=16)  # one batched world
"""

import warnings

# SAPIEN warns on import that it found no system Vulkan; we never render with it.
warnings.filterwarnings("ignore", module="sapien._vulkan_tricks")

import gymnasium as gym  # noqa: E402

from . import errors  # noqa: E402, F401 (bound here also when safenav_recipes.errors loaded it first)
from .errors import InputError  # noqa: E402
from .preset import DEFAULT_ROBOT, PAPER, PRESETS, RELEASED, Preset, get_preset  # noqa: E402
from .robots import RobotFileError, RobotSpec, load_robot, robot_names  # noqa: E402
from .room import RoomFileError, RoomSpec, get_room, load_room, room_names  # noqa: E402

__all__ = ["DEFAULT_ROBOT", "PAPER", "PRESETS", "RELEASED", "InputError", "Preset", "RobotFileError", "RobotSpec",
           "RoomFileError", "RoomSpec", "get_preset", "get_room", "gym_id", "load_robot", "load_room", "robot_names",
           "room_names", "GYM_IDS", "PRESET_OF"]


def gym_id(room: str, preset: str = "paper") -> str:
    """Gymnasium id of a shipped room in a shipped preset, e.g. "finalEnv" -> "SafeNav/FinalEnv-v0",
    ("finalEnv", "released") -> "SafeNav/FinalEnvReleased-v0"."""
    from .gym_env import preset_gym_id

    return preset_gym_id(room, preset)


GYM_IDS = {gym_id(name, p): name for p in PRESETS for name in room_names()}
"""Every registered id -> its room (`PRESET_OF` gives its preset)."""
PRESET_OF = {gym_id(name, p): p for p in PRESETS for name in room_names()}
"""Every registered id -> its preset."""

for _id, _room in GYM_IDS.items():
    if _id not in gym.registry:
        # The step limit is the spec's (Gymnasium's TimeLimit truncates): each preset has its own ids, so that
        # max_episode_steps is its preset's limit. The vector entry point steps all envs in one world.
        _limit = PRESETS[PRESET_OF[_id]].max_steps
        gym.register(id=_id, entry_point="safenav.gym_env:SafeNavEnv",
                     vector_entry_point="safenav.vector_env:SafeNavVectorEnv", max_episode_steps=_limit,
                     kwargs={"room": _room, "preset": PRESET_OF[_id], "time_limit": _limit})
