"""safenav: the eight rooms of the paper as SAPIEN environments (Gymnasium and TorchRL).

Importing this package registers the Gymnasium ids, so from a fresh interpreter:

    import gymnasium as gym
    env = gym.make("safenav:SafeNav/FinalEnv-v0")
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
           "room_names", "GYM_IDS"]


def gym_id(room: str) -> str:
    """Gymnasium id of a shipped room, e.g. "finalEnv" -> "SafeNav/FinalEnv-v0"."""
    return f"SafeNav/{room[0].upper()}{room[1:]}-v0"


GYM_IDS = {gym_id(name): name for name in room_names()}

for _id, _room in GYM_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="safenav.gym_env:SafeNavEnv", kwargs={"room": _room})
