"""Profiles of `artifact reproduce-all`: what a study runs, read from a TOML file.

A profile file sets the fields of `Profile` (their docstrings below say what each means):

    base = "quick"                        # optional: a built-in profile (or another profile file)
                                          # that gives every field this file does not set
    name = "mine"                         # optional: default the file's stem; results go to
                                          # runs/reproduce/<name>/
    description = "one line for --help"
    methods = ["e2e", "tol", "ft", "curricula/slow.toml"]   # curriculum names or files
    eval_rooms = ["finalEnv", "rooms/corridor.toml"]        # room names or files
    robot = "robots/mini"                 # a robot's name or folder (default: the preset's)
    properties = "properties/six.toml"    # a property file (default: the paper's Theta0..Theta4)
    train_seeds = [0, 1]
    [curricula]                           # optional: a method that trains another curriculum
    tol = "tol-authors"                   # (a name of the table may be a method of its own: methods =
                                          # [..., "tol-paper"] with tol-paper = "tol")

Paths are relative to the file that names them. A method given as a file is named by its
curriculum's `name` (its runs are "<name>-s<seed>"); a room given as a file by its `name`. Every
field is checked when the file is read, and a malformed one is an error (exit 2 from the command
line) that names the file and the field, before anything runs. The built-in profiles are such
files, shipped as package data beside this module.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import MISSING, asdict, dataclass, field, fields
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from safenav_recipes.errors import InputError
from safenav_recipes.records import without_defaults

BUILTIN_DIR: Traversable = resources.files(__package__)
"""The built-in profile files (package data)."""
BUILTIN_ORDER = ("paper", "quick", "paper-normalised", "released", "authors")
PAPER_METHODS = ("e2e", "tol", "ft")
"""The paper's three methods, which its claims are about."""
"""The built-in profiles, in the order `--help` lists them."""


class ProfileError(InputError):
    """A profile file that cannot be run; the message names the file and the field."""


@dataclass(frozen=True)
class Profile:
    """One study: what the pipeline trains, evaluates and verifies, and at what scale."""

    name: str
    """Profile id; results go to results/<name>/ (or runs/reproduce/<name>/)."""
    train_profile: str
    """Budget scale passed to training: "paper" (the curricula's budgets, 6M steps a run) or "quick" (1/100)."""
    methods: tuple[str, ...]
    """Training methods compared: curriculum names (recipes/curricula/) or curriculum files."""
    train_seeds: tuple[int, ...]
    """Training seeds per method (paper: 3 randomly seeded runs)."""
    eval_rooms: tuple[str, ...]
    """Rooms of the testing experiment (paper: finalEnv and the five unseen rooms): names or room files."""
    eval_seeds: tuple[int, ...]
    """Evaluation seeds (paper: three seeded runs)."""
    eval_episodes: int
    """Episodes per (policy, room, seed) (paper: 1000)."""
    eval_model: str
    """Which checkpoint of a run is tested: "best" = highest rolling success in the last stage, or a file stem."""
    verify_models: int
    """Best checkpoints per run that are verified (paper Table 2: the 5 best models)."""
    verify_half_width: float
    """Half-width of the violation-rate estimate's confidence interval."""
    verify_confidence: float
    """Confidence level of that interval."""
    bracket_boxes: int
    """Sub-boxes bounded per property for the certified bracket (a box budget keeps results bit-identical)."""
    preset: str = "paper"
    """Agent preset of the trained runs (safenav.preset): the world, the reward and the network size."""
    realizable_states: int = 10_000
    """States the robot can meet in the test rooms, per property, over which the violation rate is measured."""
    certify_states: int = 1_000
    """Of those, per property, the states whose certified radius is computed."""
    reference_policies: bool = False
    """Also evaluate and verify the authors' released networks (authors:e2e, :tol, :ft; released preset only)."""
    learner: str = "artifact"
    """Named learner of the trainings (safenav_recipes.learners): "artifact" or "authors"."""
    also_evaluate: tuple[str, ...] = ()
    """Further checkpoints of every trained run evaluated beside `eval_model`, each in eval-<name>/ (e.g.
    "authors-rule": the network the authors' checkpoint rule saved last; learners with the rule only). The
    report sets the claims each gives beside eval_model's."""
    verify_seeds: tuple[int, ...] | None = None
    """The training seeds whose runs are verified (box estimates and realizable states: Table 2, C4, C5), a
    subset of train_seeds; None = every training seed. Evaluation always covers every seed."""
    shared_prefixes: bool | tuple[str, ...] = False
    """Train the stages that a method's curriculum shares with an earlier method's once: the later run starts
    from the earlier one's checkpoint at the end of the shared stages (exact: safenav_recipes.shared_prefix).
    True: every method that can; a list of methods: those only (so that adding a method to a study leaves the
    runs of the others, and their keys, as they were)."""
    curricula: tuple[tuple[str, str], ...] = ()
    """(method, curriculum) pairs where a method trains another curriculum than its own, e.g. ("tol", "tol-authors")."""
    variants: tuple[tuple[str, str], ...] = ()
    """(method, paper method) pairs: a method that is another recipe of one of the paper's methods, e.g.
    ("tol-layer0", "tol"). The report measures that paper method's claims again with the variant in its place
    (C2 and the seed lottery for a ToL recipe) and sets its weights against that method's released network."""
    robot: str | None = None
    """The robot (a name under envs/robots/ or a robot folder); None = the preset's own."""
    properties: str | None = None
    """The property file verified (by meaning); None = the paper's Theta0..Theta4 (properties/theta.toml)."""
    description: str = field(default="", compare=False, metadata={"record": False})
    """One line on what the profile runs, for `artifact reproduce-all --help`; not part of the results' records."""
    files: tuple[tuple[str, str, str], ...] = field(default=(), compare=False, metadata={"record": False})
    """(kind, name, path) of the study's own files: kind "curriculum", "room", "robot" or "properties". The
    records name them; their content is part of the step keys; their paths are not recorded."""

    @property
    def prefix_methods(self) -> tuple[str, ...]:
        """The methods whose runs may start from an earlier method's shared prefix."""
        if isinstance(self.shared_prefixes, bool):
            return self.methods if self.shared_prefixes else ()
        return self.shared_prefixes

    @property
    def verified_seeds(self) -> tuple[int, ...]:
        """The training seeds whose runs are verified."""
        return self.train_seeds if self.verify_seeds is None else self.verify_seeds

    def curriculum(self, method: str) -> str:
        """The curriculum a method trains in this profile (its own unless `curricula` says otherwise)."""
        return dict(self.curricula).get(method, method)

    def file_of(self, kind: str, name: str) -> str | None:
        """The study's own file for a curriculum, room, robot or property file of that name; None = shipped."""
        return next((p for k, n, p in self.files if k == kind and n == name), None)

    def as_dict(self) -> dict:
        """The profile as records hold it: the added fields at their defaults left out (safenav_recipes.records)."""
        d = {k: v for k, v in asdict(self).items() if k not in _NOT_RECORDED}
        return without_defaults(d, "profile")


_NOT_RECORDED = frozenset(f.name for f in fields(Profile) if not f.metadata.get("record", True))
REQUIRED = tuple(f.name for f in fields(Profile) if f.default is MISSING and f.default_factory is MISSING)
"""The fields a profile file without a `base` must set."""
SETTABLE = tuple(f.name for f in fields(Profile) if f.name != "files")
"""The fields a profile file may set (beside `base`)."""


# -- reading a profile file -----------------------------------------------------------


@dataclass
class _Reader:
    """The checks of one file's fields; `deep` ones open the files the profile names (not for built-ins)."""

    source: str
    """The file, for the messages."""
    folder: Path | None
    """Where its relative paths start; None for a built-in (it names shipped files only)."""
    deep: bool
    files: dict[tuple[str, str], str] = field(default_factory=dict)
    shipped: set[tuple[str, str]] = field(default_factory=set)

    def fail(self, key: str, problem: str) -> ProfileError:
        return ProfileError(f"{self.source}: field {key!r}: {problem}")

    def path(self, key: str, value: str) -> Path:
        if self.folder is None:
            raise self.fail(key, f"{value!r}: a built-in profile names shipped files only")
        p = Path(value)
        return p if p.is_absolute() else self.folder / p

    def own(self, key: str, kind: str, name: str, path: Path) -> None:
        """The study's own file for `name`; one name, one file."""
        held = self.files.get((kind, name))
        if (kind, name) in self.shipped or (held is not None and held != str(path)):
            raise self.fail(key, f"two {kind} files are named {name!r} ({held or 'the shipped one'} and {path}); "
                                 "give one of them another name")
        self.files[(kind, name)] = str(path)

    def ship(self, key: str, kind: str, name: str) -> None:
        if (kind, name) in self.files:
            raise self.fail(key, f"{name!r} names both the shipped {kind} and {self.files[(kind, name)]}; "
                                 "give the file another name")
        self.shipped.add((kind, name))


def _int(r: _Reader, key: str, v: Any, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise r.fail(key, f"must be an integer >= {low}, got {v!r}")
    return v


def _float(r: _Reader, key: str, v: Any, low: float, high: float, *, high_in: bool) -> float:
    """A number in (low, high), or (low, high] where `high_in`."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not (low < v < high or high_in and v == high):
        raise r.fail(key, f"must be a number in ({low}, {high}{']' if high_in else ')'}, got {v!r}")
    return float(v)


def _bool(r: _Reader, key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise r.fail(key, f"must be true or false, got {v!r}")
    return v


def _text(r: _Reader, key: str, v: Any) -> str:
    if not isinstance(v, str):
        raise r.fail(key, f"must be a string, got {v!r}")
    return v


def _models(r: _Reader, key: str, v: Any) -> int:
    from safenav_recipes.run_dir import N_BEST

    v = _int(r, key, v, 1)
    if v > N_BEST:
        raise r.fail(key, f"must be at most {N_BEST} (the best checkpoints a run keeps), got {v}")
    return v


def _str(r: _Reader, key: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise r.fail(key, f"must be a non-empty string, got {v!r}")
    return v


def _list(r: _Reader, key: str, v: Any, item, what: str) -> tuple:
    if not isinstance(v, list) or not v:
        raise r.fail(key, f"must be a non-empty list of {what}, got {v!r}")
    out = tuple(item(x) for x in v)
    if len(set(out)) != len(out):
        raise r.fail(key, f"lists {sorted({x for x in out if out.count(x) > 1})[0]!r} twice")
    return out


def _seeds(r: _Reader, key: str, v: Any) -> tuple[int, ...]:
    return _list(r, key, v, lambda x: _int(r, key, x, 0), "integers >= 0")


def _choice(r: _Reader, key: str, v: Any, known) -> str:
    v = _str(r, key, v)
    if v not in known:
        raise r.fail(key, f"unknown value {v!r}; known: {list(known)}")
    return v


def _scalar_fields(r: _Reader, raw: dict[str, Any]) -> dict[str, Any]:
    """Every field but those that name files, checked."""
    from safenav_recipes.curriculum import PROFILES as SCALES
    from safenav_recipes.learners import LEARNERS

    checks = {
        "name": lambda k, v: _name(r, k, v),
        "description": lambda k, v: _text(r, k, v),
        "train_profile": lambda k, v: _choice(r, k, v, SCALES),
        "train_seeds": lambda k, v: _seeds(r, k, v),
        "eval_seeds": lambda k, v: _seeds(r, k, v),
        "eval_episodes": lambda k, v: _int(r, k, v, 1),
        "eval_model": lambda k, v: _str(r, k, v),
        "verify_models": lambda k, v: _models(r, k, v),
        "verify_half_width": lambda k, v: _float(r, k, v, 0.0, 0.5, high_in=True),
        "verify_confidence": lambda k, v: _float(r, k, v, 0.0, 1.0, high_in=False),
        "bracket_boxes": lambda k, v: _int(r, k, v, 1),
        "preset": lambda k, v: _preset(r, k, v),
        "realizable_states": lambda k, v: _int(r, k, v, 1),
        "certify_states": lambda k, v: _int(r, k, v, 0),
        "reference_policies": lambda k, v: _bool(r, k, v),
        "shared_prefixes": lambda k, v: v if isinstance(v, bool) else _list(r, k, v, lambda x: _str(r, k, x),
                                                                             "method names, or true or false"),
        "verify_seeds": lambda k, v: _seeds(r, k, v),
        "learner": lambda k, v: _choice(r, k, v, LEARNERS),
        "also_evaluate": lambda k, v: () if v == [] else _list(r, k, v, lambda x: _name(r, k, x), "checkpoint names"),
    }
    return {k: checks[k](k, raw[k]) for k in checks if k in raw}


def _name(r: _Reader, key: str, v: Any) -> str:
    v = _str(r, key, v)
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", v):
        raise r.fail(key, f"{v!r} is not a folder name (letters, digits, '.', '_', '-')")
    return v


def _preset(r: _Reader, key: str, v: Any) -> str:
    v = _str(r, key, v)
    if r.deep:
        from safenav.preset import PRESETS

        if v not in PRESETS:
            raise r.fail(key, f"unknown preset {v!r}; known presets: {sorted(PRESETS)}")
    return v


def _curriculum(r: _Reader, key: str, v: Any, d: dict[str, Any]) -> str:
    """A curriculum name or file, checked (a file is loaded as training would load it); its name."""
    from safenav_recipes.curriculum import METHODS, CurriculumError, curriculum_name, load_curriculum

    v = _str(r, key, v)
    if v in METHODS:
        r.ship(key, "curriculum", v)
        return v
    if not v.endswith(".toml"):
        raise r.fail(key, f"unknown curriculum {v!r}; known: {list(METHODS)}, or a curriculum .toml file")
    path = r.path(key, v)
    if not path.is_file():
        raise r.fail(key, f"{path}: curriculum file not found")
    try:
        name = curriculum_name(str(path))
        if r.deep:
            load_curriculum(str(path), profile=d["train_profile"], frames_per_batch=_frames_per_batch(d),
                            n_hidden=_hidden_layers(d))
    except CurriculumError as e:
        raise r.fail(key, str(e)) from None
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        raise r.fail(key, f"{path}: its name {name!r} cannot name a run (letters, digits, '.', '_', '-')")
    r.own(key, "curriculum", name, path)
    return name


def _frames_per_batch(d: dict[str, Any]) -> int:
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train_config import TrainConfig

    return learner_overrides(d.get("learner", "artifact")).get("frames_per_batch", TrainConfig.frames_per_batch)


def _hidden_layers(d: dict[str, Any]) -> int:
    from safenav.preset import get_preset

    return len(get_preset(d.get("preset", "paper")).hidden_layers)


def _room(r: _Reader, key: str, v: Any) -> str:
    """A room name or file, checked by the world's own loader; its name."""
    v = _str(r, key, v)
    if not v.endswith(".toml"):
        if r.deep:
            from safenav.room import room_names

            if v not in room_names():
                raise r.fail(key, f"unknown room {v!r}; known rooms: {room_names()}, or a room .toml file")
        r.ship(key, "room", v)
        return v
    path = r.path(key, v)
    from safenav.room import RoomFileError, load_room

    try:
        spec = load_room(path)
    except RoomFileError as e:
        raise r.fail(key, str(e)) from None
    name = spec.name or path.stem
    r.own(key, "room", name, path)
    return name


def _robot(r: _Reader, key: str, v: Any) -> str:
    """A robot's name (a folder under envs/robots/) or a robot folder; its name."""
    from ..inputs import shipped_robot

    v = _str(r, key, v)
    if "/" not in v and not v.startswith("."):
        if not shipped_robot(v).is_dir():
            raise r.fail(key, f"unknown robot {v!r} (no folder envs/robots/{v}/); or give a robot folder's path")
        r.ship(key, "robot", v)
        return v
    path = r.path(key, v)
    if not path.is_dir():
        raise r.fail(key, f"{path}: no such robot folder")
    from safenav.robots import RobotFileError, load_robot

    try:
        name = load_robot(path).name  # the name its robot.toml gives it
    except RobotFileError as e:
        raise r.fail(key, str(e)) from None
    r.own(key, "robot", name, path)
    return name


def _properties(r: _Reader, key: str, v: Any) -> str:
    """A property file by meaning (or "theta", the shipped one), checked by its loader; its name."""
    from safenav_recipes.verification.errors import VerificationInputError
    from safenav_recipes.verification.properties import load_properties

    from ..inputs import shipped_properties

    v = _str(r, key, v)
    if not v.endswith(".toml"):
        if not shipped_properties(v).is_file():
            raise r.fail(key, f"unknown property file {v!r}; shipped: 'theta', or a property .toml file")
        r.ship(key, "properties", v)
        return v
    path = r.path(key, v)
    try:
        load_properties(path)
    except VerificationInputError as e:
        raise r.fail(key, str(e)) from None
    r.own(key, "properties", path.stem, path)
    return path.stem


def _read_toml(source: Path | Traversable) -> dict[str, Any]:
    try:
        return tomllib.loads(source.read_text())
    except FileNotFoundError:
        raise ProfileError(f"{source}: profile file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ProfileError(f"{source}: not valid TOML: {e}") from None


def _parse(source: Path | Traversable, folder: Path | None, deep: bool, seen: tuple[str, ...]) -> Profile:
    raw = _read_toml(source)
    r = _Reader(str(source), folder, deep)
    unknown = sorted(set(raw) - set(SETTABLE) - {"base"})
    if unknown:
        raise r.fail(unknown[0], f"unknown field; a profile sets base, {', '.join(SETTABLE)}")
    base: Profile | None = None
    if "base" in raw:
        base = _base(r, raw["base"], deep, (*seen, str(source)))
    d: dict[str, Any] = {} if base is None else {k: v for k, v in asdict(base).items() if k not in _NOT_RECORDED}
    d["description"] = base.description if base is not None else ""
    d["name"] = Path(str(source)).name.removesuffix(".toml")
    d.update(_scalar_fields(r, raw))
    missing = [k for k in REQUIRED if k not in d and k not in raw]
    if missing:
        raise r.fail(missing[0], "missing (a profile without `base` sets every one of "
                                 f"{', '.join(REQUIRED)})")
    inherited = {(k, n): p for k, n, p in (base.files if base is not None else ())}
    if "methods" in raw:
        aliases = raw.get("curricula", {}) if isinstance(raw.get("curricula"), dict) else {}
        d["methods"] = _list(r, "methods", raw["methods"],
                             lambda x: _name(r, "methods", x) if x in aliases else _curriculum(r, "methods", x, d),
                             "curriculum names or files")
    if "curricula" in raw:
        table = raw["curricula"]
        if not isinstance(table, dict):
            raise r.fail("curricula", f"must be a table of method = curriculum, got {table!r}")
        for m in table:
            if m not in d["methods"]:
                raise r.fail("curricula", f"{m!r} is not one of the methods {list(d['methods'])}")
        d["curricula"] = tuple((m, _curriculum(r, "curricula", c, d)) for m, c in table.items())
    if "variants" in raw:
        table = raw["variants"]
        if not isinstance(table, dict):
            raise r.fail("variants", f"must be a table of method = paper method, got {table!r}")
        for m, paper in table.items():
            if m not in d["methods"]:
                raise r.fail("variants", f"{m!r} is not one of the methods {list(d['methods'])}")
            if paper not in PAPER_METHODS or paper == m:
                raise r.fail("variants", f"{m} = {paper!r}: a variant names one of the paper's methods "
                                         f"{list(PAPER_METHODS)} other than itself")
        d["variants"] = tuple(table.items())
    if "eval_rooms" in raw:
        d["eval_rooms"] = _list(r, "eval_rooms", raw["eval_rooms"], lambda x: _room(r, "eval_rooms", x),
                                "room names or files")
    if "robot" in raw:
        d["robot"] = _robot(r, "robot", raw["robot"])
    if "properties" in raw:
        d["properties"] = _properties(r, "properties", raw["properties"])
    # A base's curriculum for a method this profile does not train is dropped, and so is its file.
    d["curricula"] = tuple((m, c) for m, c in d.get("curricula", ()) if m in d["methods"])
    d["variants"] = tuple(tuple(x) for x in d.get("variants", ()) if x[0] in d["methods"])
    own = {**{k: p for k, p in inherited.items() if k not in r.shipped}, **r.files}
    d["files"] = tuple(sorted((k, n, p) for (k, n), p in own.items() if _uses(d, k, n)))
    d["methods"], d["train_seeds"], d["eval_rooms"], d["eval_seeds"] = (
        tuple(d[k]) for k in ("methods", "train_seeds", "eval_rooms", "eval_seeds"))
    d["curricula"] = tuple(tuple(x) for x in d.get("curricula", ()))
    d["also_evaluate"] = _also_evaluate(r, d)
    if not isinstance(d.get("shared_prefixes", False), bool):
        outside = [m for m in d["shared_prefixes"] if m not in d["methods"]]
        if outside:
            raise r.fail("shared_prefixes", f"{outside[0]!r} is not one of the methods {list(d['methods'])}")
        d["shared_prefixes"] = tuple(d["shared_prefixes"])
    if d.get("verify_seeds") is not None:
        d["verify_seeds"] = tuple(d["verify_seeds"])
        outside = [s for s in d["verify_seeds"] if s not in d["train_seeds"]]
        if outside:
            raise r.fail("verify_seeds", f"seed {outside[0]} is not one of the train_seeds {list(d['train_seeds'])}")
    return Profile(**d)


def _also_evaluate(r: _Reader, d: dict[str, Any]) -> tuple[str, ...]:
    """The further checkpoints, checked against what the profile's runs save."""
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.run_dir import RULE_CHECKPOINT

    names = tuple(d.get("also_evaluate", ()))
    if d["eval_model"] in names:
        raise r.fail("also_evaluate", f"{d['eval_model']!r} is the eval_model, evaluated already")
    rule = learner_overrides(d.get("learner", "artifact")).get("rule_success_e2e") is not None
    if RULE_CHECKPOINT in names and not rule:
        raise r.fail("also_evaluate", f"{RULE_CHECKPOINT!r}: the learner {d.get('learner', 'artifact')!r} has no "
                                      "checkpoint rule (the authors' learner has)")
    if "best" in names:
        raise r.fail("also_evaluate", "'best' is a set of checkpoints, not one; name a checkpoint file's stem")
    return names


def _uses(d: dict[str, Any], kind: str, name: str) -> bool:
    """Whether the profile's fields name this file (a base's file the profile no longer uses is dropped)."""
    if kind == "curriculum":
        return name in {dict(d.get("curricula", ())).get(m, m) for m in d["methods"]}
    if kind == "room":
        return name in d["eval_rooms"]
    return d.get(kind) == name


def _base(r: _Reader, value: Any, deep: bool, seen: tuple[str, ...]) -> Profile:
    value = _str(r, "base", value)
    if value.endswith(".toml"):
        path = r.path("base", value)
        if str(path) in seen:
            raise r.fail("base", f"{path} is its own base (through {' -> '.join(seen)})")
        if not path.is_file():
            raise r.fail("base", f"{path}: profile file not found")
        return _parse(path, path.parent, deep, seen)
    if value in PROFILES:
        return PROFILES[value]
    if value in BUILTIN_ORDER and value not in _LOADING:  # a built-in's base, read while the built-ins load
        return _builtin(value)
    raise r.fail("base", f"unknown profile {value!r}; built-in profiles: {list(PROFILES) or list(BUILTIN_ORDER)}")


def load_profile(path: str | Path) -> Profile:
    """Read and check a profile file; its relative paths start at its folder."""
    path = Path(path)
    return _parse(path, path.parent, deep=True, seen=())


_LOADING: set[str] = set()


def _builtin(name: str) -> Profile:
    if name in PROFILES:
        return PROFILES[name]
    _LOADING.add(name)
    try:
        # Built-ins name shipped files only; their deep checks are the tests' (importing the world here
        # would cost every `--help`).
        return _parse(BUILTIN_DIR / f"{name}.toml", None, deep=False, seen=())
    finally:
        _LOADING.discard(name)


PROFILES: dict[str, Profile] = {}
"""The built-in profiles by name (and any a caller registers)."""
for _name_ in BUILTIN_ORDER:
    PROFILES[_name_] = _builtin(_name_)
PAPER, QUICK, PAPER_NORMALISED, RELEASED, AUTHORS = (PROFILES[n] for n in BUILTIN_ORDER)


def get_profile(name_or_file: str) -> Profile:
    """A built-in profile by name, or a profile file by path; a clear error names the known ones."""
    if name_or_file in PROFILES:
        return PROFILES[name_or_file]
    if name_or_file.endswith(".toml"):
        return load_profile(name_or_file)
    raise InputError(f"unknown profile {name_or_file!r}; known profiles: {sorted(PROFILES)} (or a profile .toml file)")
