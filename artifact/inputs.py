"""The files a pipeline step reads, and their content hashes: part of every step's key.

A step's key covers its configuration, the keys of the steps it reads and the content of every
data file it reads: its curriculum and the curriculum's rooms, the rooms it evaluates in, the
property file, the robot's files, the authors' network it tests. A changed file reruns exactly
the steps that read it and those downstream. Code (Python modules, the presets) is not an input:
each record names the code version that made it, and `reproduce-all` says where that differs.

Each input has a label that names it without a path ("curriculum:tol", "room:envTest1",
"robot:rb_kairos/rb_kairos.urdf", "properties:theta", "network:authors-tol"), so records hold no
path of the machine, and a study's own file and the shipped one of the same name are told apart
by content. A TOML file is hashed by what it holds (its parsed tables), so comments and layout do
not count; any other file by its bytes.

A data file added later (the robot's robot.toml, once its constants left the code) is listed with its
first content (`ADDED_FILE`): a record that lacks it is taken as made with that content, and a key leaves
it out while it holds it, so records made before it existed keep their keys until the file is edited.

Records made before input hashes existed hold none. Such a record is taken as made with the
shipped data files as they were then (`LEGACY_INPUTS`, package data): it stays valid while each
of its inputs listed there is unchanged, and reruns when one has changed. Inputs that were not
data files then (the robot's constants were code) are covered by the code version.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import tomllib
from functools import cache
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

LEGACY_FILE: Traversable = resources.files(__package__) / "legacy_inputs.json"
"""The content hashes of the shipped data files when step records held no input hashes."""
ADDED_FILE: Traversable = resources.files(__package__) / "added_inputs.json"
"""The shipped data files added since, each with its first content hash."""


def digest(path: str | Path | Traversable) -> str:
    """A file's content hash: of its parsed tables for TOML, of its bytes otherwise."""
    file = Path(path) if isinstance(path, str) else path
    data = file.read_bytes()
    if file.name.endswith(".toml"):
        # A file that does not parse keys by its bytes; its loader will say what is wrong with it.
        with contextlib.suppress(tomllib.TOMLDecodeError, UnicodeDecodeError):
            data = json.dumps(tomllib.loads(data.decode()), sort_keys=True, separators=(",", ":"),
                              default=str).encode()
    return hashlib.sha256(data).hexdigest()[:16]


@cache
def legacy_inputs() -> dict[str, str]:
    """Label -> content hash of the shipped data files that records without input hashes were made with."""
    return json.loads(LEGACY_FILE.read_text())["inputs"]


@cache
def added_inputs() -> dict[str, str]:
    """Label -> first content hash of each shipped data file that became an input after records were made."""
    return {label: v["hash"] for label, v in json.loads(ADDED_FILE.read_text())["inputs"].items()}


def keyed_inputs(digests: dict[str, str]) -> dict[str, str]:
    """The inputs a step's key covers: all but the added files that still hold their first content."""
    added = added_inputs()
    return {label: h for label, h in digests.items() if added.get(label) != h}


def as_read(record_inputs: dict[str, str], labels) -> dict[str, str]:
    """A record's inputs with each added file it does not list (of `labels`) at its first content."""
    added = added_inputs()
    return {**{k: added[k] for k in labels if k in added}, **record_inputs}


# -- the shipped files, by label ----------------------------------------------------------


def shipped_curriculum(name: str) -> Traversable:
    from safenav_recipes.curriculum import CURRICULA_DIR

    return CURRICULA_DIR / f"{name}.toml"


def shipped_room(name: str) -> Traversable:
    from safenav.room import ROOMS_DIR

    return ROOMS_DIR / f"{name}.toml"


def shipped_robot(name: str) -> Traversable:
    return resources.files("safenav.robots") / name


def shipped_properties(name: str) -> Traversable:
    # Beside safenav_recipes.verification.properties.DEFAULT_FILE; named from the parent package, as
    # importing the verification package imports torch.
    return resources.files("safenav_recipes") / "verification" / "properties" / f"{name}.toml"


def shipped_network(method: str) -> Traversable:
    """The file of the authors' released network for `method` (recipes/authors_nets)."""
    from safenav_recipes.authors import DATA_DIR, NETWORKS

    return DATA_DIR / NETWORKS[f"authors:{method}"][0]


def robot_files(folder: Path | Traversable) -> list[tuple[str, Path | Traversable]]:
    """(name inside the folder, file) of a robot folder's data files: everything but its Python modules."""
    found: list[tuple[str, Path | Traversable]] = []

    def walk(d: Path | Traversable, prefix: str) -> None:
        for f in sorted(d.iterdir(), key=lambda f: f.name):
            if f.is_dir():
                if f.name != "__pycache__":
                    walk(f, f"{prefix}{f.name}/")
            elif not f.name.endswith((".py", ".pyc")):
                found.append((prefix + f.name, f))

    walk(folder, "")
    return found


DEFAULT_PROPERTIES = "theta"
"""The shipped property file a profile verifies unless it names another."""

_SHIPPED = {"curriculum": shipped_curriculum, "room": shipped_room, "properties": shipped_properties,
            "network": lambda run: shipped_network(run.removeprefix("authors-"))}


def shipped_input(kind: str, name: str) -> tuple[str, str]:
    """(label, path) of a shipped curriculum, room, property file or network ("network", "authors-tol")."""
    return f"{kind}:{name}", str(_SHIPPED[kind](name))


def preset_robot(preset: str) -> str:
    """The robot a preset drives when a profile names none."""
    from safenav.preset import get_preset

    return get_preset(preset).robot.name


def robot_inputs(name: str, folder: str | None = None) -> tuple[tuple[str, str], ...]:
    """(label, path) of a robot's data files: a study's robot folder, or the shipped robot of that name."""
    base = Path(folder) if folder is not None else shipped_robot(name)
    return tuple((f"robot:{name}/{rel}", str(f)) for rel, f in robot_files(base))


def room_name(path: str | Path) -> str:
    """The name a room file gives itself (its stem where it names none), read without checking the room."""
    p = Path(path)
    try:
        name = tomllib.loads(p.read_text()).get("name")
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        name = None  # the trainer's loader will say what is wrong with it
    return name if isinstance(name, str) and name else p.stem


def curriculum_room_inputs(path: str) -> tuple[tuple[str, str], ...]:
    """(label, path) of the rooms a curriculum file's stages train in, once each."""
    from safenav_recipes.curriculum import curriculum_rooms

    out: dict[str, str] = {}
    for room in curriculum_rooms(path):
        if not isinstance(room, str):
            continue  # the trainer's loader names the stage
        label, file = (f"room:{room_name(room)}", room) if room.endswith(".toml") else shipped_input("room", room)
        out.setdefault(label, file)
    return tuple(out.items())


def shipped_inputs() -> dict[str, str]:
    """Label -> content hash of every shipped data file a step can read (what `LEGACY_FILE` froze, and the
    files added since: `ADDED_FILE`)."""
    from safenav.room import room_names
    from safenav_recipes.curriculum import METHODS

    out = {f"curriculum:{m}": digest(shipped_curriculum(m)) for m in METHODS}
    out |= {f"room:{r}": digest(shipped_room(r)) for r in room_names()}
    from safenav.robots import robot_names

    out |= {f"robot:{r}/{name}": digest(f) for r in robot_names() for name, f in robot_files(shipped_robot(r))}
    out |= {"properties:theta": digest(shipped_properties("theta"))}
    out |= {f"network:authors-{m}": digest(shipped_network(m)) for m in ("e2e", "tol", "ft")}
    return dict(sorted(out.items()))
