"""A study built from files alone: a fourth curriculum, a new test room, a second robot and a sixth property,
named by a profile file. The pipeline runs it to the end (real trainings, evaluations, verifications, report
and summary, at a tiny scale); every new item shows in the tables, figures, REPORT.md and SUMMARY.md; and an
edit of any one of the files reruns exactly the steps that read it."""

import json
import shutil
from pathlib import Path

import pytest

from safenav_artifact.cli import main

ROOT = Path(__file__).resolve().parents[1]

PROFILE = '''base = "quick"
name = "open-study"
train_profile = "paper"
methods = ["curricula/e2e.toml", "curricula/tol.toml", "curricula/ft.toml", "curricula/tol-slow.toml"]
train_seeds = [0]
eval_rooms = ["finalEnv", "rooms/corridor.toml"]
eval_seeds = [0]
eval_episodes = 2
robot = "robots/mini_base"
properties = "properties/six.toml"
verify_models = 1
verify_half_width = 0.05
verify_confidence = 0.9
bracket_boxes = 8
realizable_states = 20
certify_states = 2
'''

# Budgets of one PPO update a stage, as written (train_profile "paper" keeps them).
CURRICULA = {
    "e2e": '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = []\n',
    "tol": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
           '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = [0, 1]\n',
    "ft": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
          '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = []\n',
    # The fourth method: three stages, freezing the first layer only after the second.
    "tol-slow": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
                '[[stages]]\nroom = "intEnv"\nsteps = 6000\nfreeze = []\n'
                '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = [0]\n',
}

CORRIDOR = '''# A long corridor between two walls of boxes, a pillar in its middle.
name = "corridor"
role = "test"

[walls]
interior = [48.0, 48.0]
thickness = 2.0
height = 5.0

[spawn]
grid = [-20, 19]

[goal]
size = [1.0, 1.0]

[[box]]
name = "north wall"
center = [0.0, 6.0]
size = [36.0, 1.5]
yaw_deg = 0.0
height = 5.0

[[box]]
name = "south wall"
center = [0.0, -6.0]
size = [36.0, 1.5]
yaw_deg = 0.0
height = 5.0

[[sphere]]
name = "pillar"
center = [0.0, 0.0, 1.0]
radius = 1.0
'''

SIXTH = '''
[[property]]
name = "Theta5"
description = "obstacle near in front, whatever the target: do not go straight"
near = ["front"]
allowed = ["left", "right"]
forbidden = ["straight"]
'''

METHODS = ("e2e", "tol", "ft", "tol-slow")


def _study(folder: Path) -> Path:
    for d in ("curricula", "rooms", "properties", "robots"):
        (folder / d).mkdir(parents=True, exist_ok=True)
    for name, text in CURRICULA.items():
        (folder / "curricula" / f"{name}.toml").write_text(f'name = "{name}"\n' + text)
    (folder / "rooms" / "corridor.toml").write_text(CORRIDOR)
    theta = (ROOT / "recipes" / "verification" / "properties" / "theta.toml").read_text()
    (folder / "properties" / "six.toml").write_text(theta + SIXTH)
    robot = folder / "robots" / "mini_base"
    shutil.copytree(ROOT / "envs" / "robots" / "compact_base", robot)
    spec = robot / "robot.toml"
    spec.write_text(spec.read_text().replace('name = "compact_base"', 'name = "mini_base"'))
    (folder / "study.toml").write_text(PROFILE)
    return folder / "study.toml"


def _plan(profile: Path, out: Path, capsys) -> set[str]:
    """The steps `reproduce-all --plan` would run."""
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out), "--plan"]) == 0
    return {x.split()[1] for x in capsys.readouterr().out.splitlines() if x.startswith("run ")}


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    home = tmp_path_factory.mktemp("open")
    profile = _study(home)
    out = home / "results" / "open-study"
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out), "--jobs", "1", "--no-compare"]) == 0
    assert main(["summarize", str(out), "--results", str(home / "results")]) == 0
    return home, profile, out


def test_every_new_item_is_in_the_tables_figures_and_reports(study):
    home, _, out = study
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["profile"]["methods"] == list(METHODS)
    assert manifest["profile"]["robot"] == "mini_base" and manifest["profile"]["properties"] == "six"
    # The robot drove: the evaluation names it, and its own spawn rule and footprint made the episodes.
    summary = json.loads((out / "eval" / "tol-slow-s0" / "summary.json").read_text())
    assert summary["robot"] == "mini_base" and {r["room"] for r in summary["summary"]} == {"finalEnv", "corridor"}
    config = json.loads((out / "runs" / "tol-slow-s0" / "config.json").read_text())
    assert config["robot"] == str(out.parent.parent / "robots" / "mini_base") or config["robot"].endswith("mini_base")
    assert [s["room"] for s in config["curriculum"]["stages"]] == ["baseEnv", "intEnv", "finalEnv"]
    # The study's files travel with its results, so its report and replays find them.
    for rel in ("rooms/corridor.toml", "curricula/tol-slow.toml", "properties/six.toml", "robots/mini_base/robot.toml"):
        assert (out / "study" / rel).is_file(), rel

    table1 = (out / "tables" / "table1_collision_gain.md").read_text()
    assert "corridor" in table1 and "tol-slow" in table1.lower().replace(" ", "-") or "tol-slow" in table1
    table2 = (out / "tables" / "table2_violation_rate.md").read_text()
    assert "Theta5" in table2 and "tol-slow" in table2
    for name in ("crashes-corridor.png", "paths-corridor.png", "training.png", "testing.png"):
        assert (out / "figures" / name).stat().st_size > 10_000, name
    paths = json.loads((out / "figures" / "paths.json").read_text())
    assert set(paths) == {f"{m}-s0" for m in METHODS} and "corridor" in paths["tol-slow-s0"]["rooms"]
    report = (out / "REPORT.md").read_text()
    for item in ("tol-slow", "corridor", "Theta5", "mini_base", "figures/crashes-corridor.png"):
        assert item in report, item
    assert "six properties" in report or "6 properties" in report
    summary_md = (home / "results" / "SUMMARY.md").read_text()
    for item in ("open-study", "tol-slow", "corridor"):
        assert item in summary_md, item
    # Records and reports hold no path of this machine.
    for f in [*out.glob("steps/**/*.json"), out / "REPORT.md", out / "manifest.json", home / "results" / "SUMMARY.md"]:
        assert str(home) not in f.read_text(), f


@pytest.mark.parametrize("edit, reruns", [
    ("curricula/tol-slow.toml", {f"{k}/tol-slow-s0" for k in ("train", "evaluate", "verify", "states")}),
    ("rooms/corridor.toml", {f"{k}/{m}-s0" for k in ("evaluate", "states") for m in METHODS}),
    ("properties/six.toml", {f"{k}/{m}-s0" for k in ("verify", "states") for m in METHODS}),
    ("robots/mini_base/robot.toml", {f"{k}/{m}-s0" for k in ("train", "evaluate", "verify", "states") for m in METHODS}),
    ("study.toml", {f"evaluate/{m}-s0" for m in METHODS}),
])
def test_an_edit_of_one_file_reruns_exactly_what_reads_it(study, edit, reruns, tmp_path, capsys):
    home, _, out = study
    work = tmp_path / "records"  # plans only, on a copy of the finished folder's records: nothing runs
    shutil.copytree(out / "steps", work / "steps")
    shutil.copy(out / "manifest.json", work / "manifest.json")
    copy = tmp_path / "study"
    shutil.copytree(home, copy, ignore=shutil.ignore_patterns("results"))
    assert _plan(copy / "study.toml", work, capsys) == set(), "the same files in another folder reran steps"
    path = copy / edit
    changes = {"curricula/tol-slow.toml": ("freeze = [0]", "freeze = [0, 1]"),
               "rooms/corridor.toml": ("radius = 1.0", "radius = 1.5"),
               "properties/six.toml": ('allowed = ["left", "right"]', 'allowed = ["right"]'),
               "robots/mini_base/robot.toml": ("height = 0.35", "height = 0.30"),
               "study.toml": ("eval_episodes = 2", "eval_episodes = 3")}
    _edit(path, *changes[edit])
    assert _plan(copy / "study.toml", work, capsys) == reruns | {"report"}
