"""Studies from files: a profile file names its curricula (a fourth among them), rooms (a new one), robot (a
second one) and property file (a sixth property); each new item shows in the tables, figures, REPORT.md and
SUMMARY.md, and a step reruns exactly when a file it reads changes (real trainings, evaluations,
verifications, reports and summaries, at a tiny scale)."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from safenav_artifact.cli import main
from safenav_artifact.inputs import added_inputs, digest, legacy_inputs, shipped_input, shipped_inputs
from safenav_artifact.pipeline import Pipeline
from safenav_artifact.profiles import PROFILES, ProfileError, load_profile
from safenav_artifact.steps import build_steps

ROOT = Path(__file__).resolve().parents[1]

TINY = '''base = "quick"
name = "study"
train_profile = "paper"
methods = ["curricula/e2e.toml", "curricula/tol.toml", "curricula/ft.toml", "curricula/tol-slow.toml"]
train_seeds = [0]
eval_rooms = ["finalEnv", "rooms/envTest1.toml", "rooms/corridor.toml"]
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
"""A study from files alone: the paper's three methods and a fourth curriculum (tol-slow), a copy of a shipped
room and a new one (corridor), a second robot (mini_base, a copy of compact_base) and a sixth property
(Theta5), each its own file."""

CURRICULA = {
    "e2e": '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = []\n',
    # Budgets of one PPO update a stage, as written (train_profile "paper" keeps them).
    "tol": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
           '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = [0, 1]\n',
    "ft": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
          '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = []\n',
    # The fourth method: three stages, freezing the first layer only after the second.
    "tol-slow": '[[stages]]\nroom = "baseEnv"\nsteps = 6000\nfreeze = []\n'
                '[[stages]]\nroom = "intEnv"\nsteps = 6000\nfreeze = []\n'
                '[[stages]]\nroom = "finalEnv"\nsteps = 6000\nfreeze = [0]\n',
}
METHODS = tuple(CURRICULA)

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


def _study(folder: Path) -> Path:
    """The study's files under `folder`; its profile file."""
    for d in ("curricula", "rooms", "properties", "robots"):
        (folder / d).mkdir(parents=True, exist_ok=True)
    for name, text in CURRICULA.items():
        (folder / "curricula" / f"{name}.toml").write_text(f'name = "{name}"\n' + text)
    shutil.copy(ROOT / "envs" / "rooms" / "envTest1.toml", folder / "rooms" / "envTest1.toml")
    (folder / "rooms" / "corridor.toml").write_text(CORRIDOR)
    theta = (ROOT / "recipes" / "verification" / "properties" / "theta.toml").read_text()
    (folder / "properties" / "six.toml").write_text(theta + SIXTH)
    robot = folder / "robots" / "mini_base"
    shutil.copytree(ROOT / "envs" / "robots" / "compact_base", robot)
    _edit(robot / "robot.toml", 'name = "compact_base"', 'name = "mini_base"')
    (folder / "study.toml").write_text(TINY)
    return folder / "study.toml"


def _plan(profile: Path | str, out: Path, capsys, *extra: str) -> dict[str, str]:
    """Step id -> "run (why)" or "skip", as `reproduce-all --plan` prints them."""
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out), "--plan", *extra]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith(("run ", "skip "))]
    return {x.split()[1]: x.split(None, 2)[0] + (" " + x.split(None, 2)[2] if len(x.split(None, 2)) > 2 else "")
            for x in lines}


def _runs(plan: dict[str, str]) -> set[str]:
    return {sid for sid, what in plan.items() if what.startswith("run")}


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A study whose pipeline has run once to the end (4 trainings, 4 x 3 test steps, the report), and its
    summary."""
    home = tmp_path_factory.mktemp("study")
    profile = _study(home)
    out = home / "results" / "study"
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out), "--jobs", "1", "--no-compare"]) == 0
    assert main(["summarize", str(out), "--results", str(home / "results")]) == 0
    return home, profile, out


def test_a_study_from_files_names_its_runs_and_rooms_by_name(finished):
    home, profile, out = finished
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["profile"]["methods"] == list(METHODS)
    assert manifest["profile"]["robot"] == "mini_base" and manifest["profile"]["properties"] == "six"
    assert "files" not in manifest["profile"]
    for run in (f"{m}-s0" for m in METHODS):
        summary = json.loads((out / "eval" / run / "summary.json").read_text())
        assert sorted(r["room"] for r in summary["summary"]) == ["corridor", "envTest1", "finalEnv"]
        assert summary["robot"] == "mini_base"  # its spawn rule, footprint and lidar made the episodes
    stages = json.loads((out / "runs" / "tol-slow-s0" / "config.json").read_text())["curriculum"]["stages"]
    assert [Path(s["room"]).stem for s in stages] == ["baseEnv", "intEnv", "finalEnv"]
    # The records hold the files' labels and hashes, never their paths.
    for rec in [*out.glob("steps/**/*.json"), out / "REPORT.md", out / "manifest.json", home / "results" / "SUMMARY.md"]:
        text = rec.read_text()
        assert str(home) not in text and str(home.resolve()) not in text, rec
    train = json.loads((out / "steps" / "train" / "tol-s0.json").read_text())
    assert train["schema"] == 2 and set(train["inputs"]) == {"curriculum:tol", "room:baseEnv", "room:finalEnv",
                                                             "robot:mini_base/compact_base.urdf",
                                                             "robot:mini_base/robot.toml"}
    assert train["inputs"]["curriculum:tol"] == digest(home / "curricula" / "tol.toml")
    # The study's files travel with its results, so its report and replays find them.
    for rel in ("rooms/corridor.toml", "curricula/tol-slow.toml", "properties/six.toml", "robots/mini_base/robot.toml"):
        assert (out / "study" / rel).is_file(), rel


def test_every_new_item_is_in_the_tables_figures_and_reports(finished):
    home, _, out = finished
    table1 = (out / "tables" / "table1_collision_gain.md").read_text()
    assert "corridor" in table1 and "tol-slow" in table1
    table2 = (out / "tables" / "table2_violation_rate.md").read_text()
    assert "Theta5" in table2 and "tol-slow" in table2
    for name in ("crashes-corridor.png", "paths-corridor.png", "training.png", "testing.png"):
        assert (out / "figures" / name).stat().st_size > 10_000, name
    paths = json.loads((out / "figures" / "paths.json").read_text())
    assert set(paths) == {f"{m}-s0" for m in METHODS} and "corridor" in paths["tol-slow-s0"]["rooms"]
    report = (out / "REPORT.md").read_text()
    for item in ("tol-slow", "corridor", "Theta5", "mini_base", "figures/crashes-corridor.png", "6 properties"):
        assert item in report, item
    summary = (home / "results" / "SUMMARY.md").read_text()
    for item in ("`study`", "tol-slow", "corridor", "summary_crashes.png"):
        assert item in summary, item


def test_an_edited_curriculum_reruns_its_method_and_the_report_only(finished, capsys):
    """The stale-results case: ToL's last stage freezes one more layer; E2E and FT are not touched."""
    home, profile, out = finished
    assert _runs(_plan(profile, out, capsys)) == set(), "a finished study had steps to run"
    tol = home / "curricula" / "tol.toml"
    _edit(tol, "freeze = [0, 1]", "freeze = [0, 1, 2]")
    plan = _plan(profile, out, capsys)
    assert _runs(plan) == {"train/tol-s0", "evaluate/tol-s0", "verify/tol-s0", "states/tol-s0", "report"}
    assert plan["train/tol-s0"] == "run (input changed: curriculum:tol)"
    before = {p: p.read_bytes() for p in out.glob("steps/**/*.json")}
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out), "--jobs", "1", "--no-compare"]) == 0
    err = capsys.readouterr().err
    assert "5 of 17 steps to run" in err
    changed = {p.relative_to(out / "steps").as_posix() for p in before if p.read_bytes() != before[p]}
    assert changed == {"train/tol-s0.json", "evaluate/tol-s0.json", "verify/tol-s0.json", "states/tol-s0.json",
                       "report.json"}
    config = json.loads((out / "runs" / "tol-s0" / "config.json").read_text())
    assert config["curriculum"]["stages"][1]["freeze"] == [0, 1, 2]
    assert _runs(_plan(profile, out, capsys)) == set()


EDITS = {
    "curricula/tol-slow.toml": ("freeze = [0]", "freeze = [0, 1]"),
    "rooms/envTest1.toml": ("height = 5.0\n", "height = 4.0\n"),
    "rooms/corridor.toml": ("radius = 1.0", "radius = 1.5"),
    "properties/six.toml": ("threshold = 0.25", "threshold = 0.3"),
    "robots/mini_base/robot.toml": ("height = 0.35", "height = 0.30"),
    "study.toml": ("eval_episodes = 2", "eval_episodes = 3"),
}
"""One edit per file of the study."""
RERUNS = {
    "curricula/tol-slow.toml": {f"{k}/tol-slow-s0" for k in ("train", "evaluate", "verify", "states")},
    "rooms/envTest1.toml": {f"{k}/{m}-s0" for k in ("evaluate", "states") for m in METHODS},
    "rooms/corridor.toml": {f"{k}/{m}-s0" for k in ("evaluate", "states") for m in METHODS},
    "properties/six.toml": {f"{k}/{m}-s0" for k in ("verify", "states") for m in METHODS},
    "robots/mini_base/robot.toml": {f"{k}/{m}-s0" for k in ("train", "evaluate", "verify", "states") for m in METHODS},
    "study.toml": {f"evaluate/{m}-s0" for m in METHODS},
}
"""What each edit reruns, besides the report: the steps that read the file, and those after them."""


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edit_of_one_file_reruns_exactly_what_reads_it(finished, edit, capsys, tmp_path):
    home, profile, out = finished
    # Plans only, on a copy of the finished folder's records: nothing runs.
    work = tmp_path / "records"
    shutil.copytree(out / "steps", work / "steps")
    shutil.copy(out / "manifest.json", work / "manifest.json")
    study = tmp_path / "study"
    shutil.copytree(home, study, ignore=shutil.ignore_patterns("results"))
    new = study / "study.toml"
    assert _runs(_plan(new, work, capsys)) == set(), "the same files in another folder reran steps"
    if edit.startswith("rooms/"):  # a comment or the file's layout is not its content
        room = study / edit
        room.write_text("# my copy\n" + room.read_text())
        assert _runs(_plan(new, work, capsys)) == set()
    _edit(study / edit, *EDITS[edit])
    plan = _plan(new, work, capsys)
    assert _runs(plan) == RERUNS[edit] | {"report"}
    if edit == "study.toml":
        assert plan["evaluate/e2e-s0"] == "run (configuration changed (episodes: 2 -> 3))"


# -- records made before input hashes ----------------------------------------------


def _records_of(folder: Path, to: Path) -> Path:
    """A copy of a results folder's step records and manifest: all that a plan reads."""
    shutil.copytree(folder / "steps", to / "steps")
    shutil.copy(folder / "manifest.json", to / "manifest.json")
    return to


@pytest.mark.parametrize("name", ["quick", "paper", "paper-normalised", "released", "authors"])
def test_the_committed_results_are_finished_for_this_code(name, tmp_path, capsys):
    """Their records hold no input hashes: they stay valid while the shipped files are as they were."""
    work = _records_of(ROOT / "results" / name, tmp_path / name)
    plan = _plan(name, work, capsys)
    assert _runs(plan) == set(), {s: w for s, w in plan.items() if w != "skip"}
    assert len(plan) == len(build_steps(PROFILES[name]))


def test_an_old_record_reruns_when_a_file_it_read_has_changed_since(tmp_path, capsys):
    """A folder made before input hashes (results/paper-normalised), a profile with its own copy of tol.toml."""
    work = _records_of(ROOT / "results" / "paper-normalised", tmp_path / "paper-normalised")
    (tmp_path / "mine").mkdir()
    tol = tmp_path / "mine" / "tol.toml"
    shutil.copy(ROOT / "recipes" / "curricula" / "tol.toml", tol)
    profile = tmp_path / "paper-normalised.toml"
    profile.write_text('base = "paper-normalised"\nmethods = ["e2e", "mine/tol.toml", "ft"]\n')
    assert load_profile(profile).as_dict() == PROFILES["paper-normalised"].as_dict()
    assert _runs(_plan(profile, work, capsys)) == set(), "the same content as the shipped file reran"
    _edit(tol, "freeze = [0, 1]", "freeze = [0, 1, 2]")
    plan = _plan(profile, work, capsys)
    profile_ = PROFILES["paper-normalised"]
    tol_steps = ({f"{k}/tol-s{s}" for k in ("train", "evaluate") for s in profile_.train_seeds}
                 | {f"{k}/tol-s{s}" for k in ("verify", "states") for s in profile_.verify_seeds})
    assert _runs(plan) == tol_steps | {"report"}
    assert plan["train/tol-s0"] == "run (input changed since it ran: curriculum:tol)"


def test_the_frozen_hashes_are_the_shipped_files_of_the_last_code_without_input_hashes(tmp_path):
    """legacy_inputs.json holds what the shipped files were at its commit (git), whatever they are now."""
    doc = json.loads((ROOT / "artifact" / "legacy_inputs.json").read_text())
    paths = {"curriculum": "recipes/curricula/{}.toml", "room": "envs/rooms/{}.toml",
             "properties": "recipes/verification/properties/{}.toml", "robot": "envs/robots/{}"}
    nets = {"authors-e2e": "PPO_E2E.pth", "authors-tol": "PPO_TransferLearning.pth", "authors-ft": "PPO_FineTuning.pth"}
    added = json.loads((ROOT / "artifact" / "added_inputs.json").read_text())["inputs"]
    # Every entry is a shipped file; a file shipped later than both lists is an input like any other.
    assert set(legacy_inputs()) | set(added) <= set(shipped_inputs()), "an entry names no shipped data file"
    assert not set(legacy_inputs()) & set(added)
    frozen_at = {**{label: (h, doc["commit"]) for label, h in legacy_inputs().items()},
                 **{label: (v["hash"], v["commit"]) for label, v in added.items()}}
    assert {k: h for k, (h, _) in frozen_at.items() if k in added} == added_inputs()
    for label, (frozen, commit) in frozen_at.items():
        kind, name = label.split(":", 1)
        rel = f"recipes/authors_nets/{nets[name]}" if kind == "network" else paths[kind].format(name)
        blob = subprocess.run(["git", "show", f"{commit}:{rel}"], cwd=ROOT, capture_output=True,
                              check=True).stdout
        copy = tmp_path / label.replace(":", "_").replace("/", "_") / Path(rel).name
        copy.parent.mkdir()
        copy.write_bytes(blob)
        assert digest(copy) == frozen, label


# -- code made by another version --------------------------------------------------


OLD_COMMIT = "ff1fa78e52612c06186a2c027179b422222b483f"
"""A commit of this repository before its pipeline hashed input files."""


def test_steps_made_by_other_code_are_named_and_rerun_on_request(tmp_path, capsys):
    work = _records_of(ROOT / "results" / "quick", tmp_path / "quick")
    for record in (work / "steps").rglob("*.json"):  # as if an older commit had made every step
        doc = json.loads(record.read_text())
        record.write_text(json.dumps({**doc, "code_version": OLD_COMMIT}))
    assert main(["reproduce-all", "--profile", "quick", "--out", str(work), "--plan"]) == 0
    out = capsys.readouterr().out
    assert "37 of 37 steps were made by other code than this" in out and "reused as they are" in out
    assert "37 steps by ff1fa78e:" in out and "code files that differ: " in out
    assert "skip  train/tol-s0  (made by ff1fa78e)" in out
    plan = _plan("quick", work, capsys, "--rerun-changed-code")
    assert len(_runs(plan)) == 37 and plan["train/e2e-s0"] == "run (made by other code (ff1fa78e))"


# -- malformed profile files ---------------------------------------------------------


BAD = [
    ("unknown-field", 'base = "quick"\nepisodes = 3\n', "field 'episodes': unknown field"),
    ("wrong-type", 'base = "quick"\ntrain_seeds = [0, "one"]\n', "field 'train_seeds': must be an integer >= 0"),
    ("repeated", 'base = "quick"\neval_seeds = [1, 1]\n', "field 'eval_seeds': lists 1 twice"),
    ("no-base", 'methods = ["e2e"]\n', "field 'train_profile': missing"),
    ("unknown-base", 'base = "huge"\n', "field 'base': unknown profile 'huge'"),
    ("self-base", 'base = "self-base.toml"\n', "field 'base': "),
    ("unknown-method", 'base = "quick"\nmethods = ["e2e", "slow"]\n', "field 'methods': unknown curriculum 'slow'"),
    ("missing-curriculum", 'base = "quick"\nmethods = ["none.toml"]\n', "field 'methods': "),
    ("bad-curriculum", 'base = "quick"\nmethods = ["bad-stage.toml"]\n', "field 'methods': "),
    ("unknown-room", 'base = "quick"\neval_rooms = ["finalEnv", "attic"]\n', "field 'eval_rooms': unknown room 'attic'"),
    ("bad-room", 'base = "quick"\neval_rooms = ["bad-room.toml"]\n', "field 'eval_rooms': "),
    ("unknown-robot", 'base = "quick"\nrobot = "hoverboard"\n', "field 'robot': unknown robot 'hoverboard'"),
    ("bad-robot", 'base = "quick"\nrobot = "./bad-robot"\n', "robot.toml: field lidar.height"),
    ("missing-properties", 'base = "quick"\nproperties = "none.toml"\n', "field 'properties': "),
    ("half-width", 'base = "quick"\nverify_half_width = 0.7\n', "field 'verify_half_width': must be a number in"),
    ("models", 'base = "quick"\nverify_models = 6\n', "field 'verify_models': must be at most 5"),
    ("preset", 'base = "quick"\npreset = "moon"\n', "field 'preset': unknown preset 'moon'"),
    ("twice-named", 'base = "quick"\nmethods = ["tol", "copy-of-tol.toml"]\n', "field 'methods': "),
    ("curricula-method", 'base = "quick"\n[curricula]\nslow = "tol"\n', "field 'curricula': 'slow' is not one of"),
    ("not-toml", 'base = "quick"\nmethods = [\n', "not valid TOML"),
]


@pytest.mark.parametrize("case,text,message", BAD, ids=[b[0] for b in BAD])
def test_a_malformed_profile_file_is_refused_before_anything_runs(case, text, message, tmp_path, capsys):
    (tmp_path / "bad-stage.toml").write_text('[[stages]]\nroom = "finalEnv"\nsteps = 0\n')
    (tmp_path / "bad-room.toml").write_text('name = "bad"\n[walls]\ninterior = [-1.0, 4.0]\n')
    shutil.copytree(ROOT / "envs" / "robots" / "compact_base", tmp_path / "bad-robot")
    _edit(tmp_path / "bad-robot" / "robot.toml", "height = 0.35", "height = 0.1")  # inside its collider
    (tmp_path / "copy-of-tol.toml").write_text((ROOT / "recipes" / "curricula" / "tol.toml").read_text())
    profile = tmp_path / f"{case}.toml"
    profile.write_text(text)
    out = tmp_path / "out"
    assert main(["reproduce-all", "--profile", str(profile), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {profile}") and message in err, err
    assert not out.exists(), "a malformed profile left a folder behind"
    with pytest.raises(ProfileError):
        load_profile(profile)


# -- one rule for what records leave out; one layout --------------------------------


@pytest.mark.parametrize("name", ["quick", "paper", "paper-normalised", "released", "authors"])
def test_the_built_in_profile_files_are_the_profiles_the_committed_results_record(name):
    manifest = json.loads((ROOT / "results" / name / "manifest.json").read_text())
    assert json.loads(json.dumps(PROFILES[name].as_dict())) == manifest["profile"]
    report = json.loads((ROOT / "results" / name / "steps" / "report.json").read_text())
    assert report["config"]["profile"] == manifest["profile"]


def test_added_fields_stay_out_of_records_at_their_defaults():
    from dataclasses import replace

    from safenav_recipes.records import FIELDS, SCHEMA, with_defaults, without_defaults

    quick = PROFILES["quick"]
    assert max(f.schema for f in FIELDS) <= SCHEMA
    for field in ("robot", "properties", "preset", "learner", "reference_policies", "curricula"):
        assert field not in quick.as_dict()
    mine = replace(quick, robot="rb_kairos", properties="theta")  # named, though each is the default's
    assert mine.as_dict() == {**quick.as_dict(), "robot": "rb_kairos", "properties": "theta"}
    assert with_defaults(quick.as_dict(), "profile")["robot"] is None
    # A value read back from JSON (a list) is the default as much as the tuple is.
    assert without_defaults({"curricula": [], "name": "x"}, "profile") == {"name": "x"}
    steps = {s.id: s.config for s in build_steps(mine)}
    assert steps["train/tol-s0"]["robot"] == "rb_kairos" and steps["evaluate/tol-s0"]["robot"] == "rb_kairos"
    assert steps["verify/tol-s0"]["properties"] == "theta" and "robot" not in steps["verify/tol-s0"]
    assert not any("robot" in c or "properties" in c for c in (s.config for s in build_steps(quick)))


def test_the_layout_names_every_file_the_steps_write(finished):
    from safenav_artifact.layout import ResultsDir, parse_run_name, reference_run, run_name

    out = ResultsDir(finished[2])
    assert parse_run_name(run_name("tol", 2)) == ("tol", 2) and parse_run_name(reference_run("ft")) == ("authors-ft", 0)
    for run in (f"{m}-s0" for m in METHODS):
        for path in (out.eval_summary(run), out.episodes(run), out.verify(run), out.states(run), out.run(run).done):
            assert path.is_file(), path
    assert {p.relative_to(out.steps).as_posix() for p in out.records()} == {
        f"{k}/{m}-s0.json" for k in ("train", "evaluate", "verify", "states") for m in METHODS
    } | {"report.json"}
    assert out.manifest.is_file() and out.report.is_file() and out.table("claims.json").is_file()


def test_a_curriculum_names_rooms_beside_it_and_a_robot_folder_is_an_input(tmp_path):
    from safenav_recipes.curriculum import load_curriculum

    (tmp_path / "rooms").mkdir()
    shutil.copy(ROOT / "envs" / "rooms" / "baseEnv.toml", tmp_path / "rooms" / "start.toml")
    _edit(tmp_path / "rooms" / "start.toml", 'name = "baseEnv"', 'name = "start"')
    (tmp_path / "slow.toml").write_text('name = "slow"\n[[stages]]\nroom = "rooms/start.toml"\nsteps = 6000\n'
                                        '[[stages]]\nroom = "finalEnv"\nsteps = 6000\n')
    cur = load_curriculum(str(tmp_path / "slow.toml"), profile="paper", frames_per_batch=6000, n_hidden=3)
    assert cur.stages[0].room == str(tmp_path / "rooms" / "start.toml")
    shutil.copytree(ROOT / "envs" / "robots" / "rb_kairos", tmp_path / "robots" / "mini",
                    ignore=shutil.ignore_patterns("__pycache__"))
    _edit(tmp_path / "robots" / "mini" / "robot.toml", 'name = "rb_kairos"', 'name = "mini"')
    profile = tmp_path / "study.toml"
    profile.write_text('base = "quick"\nmethods = ["e2e", "slow.toml"]\nrobot = "robots/mini"\n')
    study = load_profile(profile)
    assert study.methods == ("e2e", "slow") and study.robot == "mini"
    steps = {s.id: s for s in build_steps(study)}
    assert dict(steps["train/slow-s0"].inputs) == {
        "curriculum:slow": str(tmp_path / "slow.toml"), "room:start": str(tmp_path / "rooms" / "start.toml"),
        "room:finalEnv": shipped_input("room", "finalEnv")[1],
        "robot:mini/rb_kairos.urdf": str(tmp_path / "robots" / "mini" / "rb_kairos.urdf"),
        "robot:mini/robot.toml": str(tmp_path / "robots" / "mini" / "robot.toml")}
    assert "robot:mini/rb_kairos.urdf" in dict(steps["evaluate/e2e-s0"].inputs)
    assert not any(k.startswith("robot:") for k in dict(steps["verify/e2e-s0"].inputs))
    keys = Pipeline(list(steps.values()), tmp_path / "out").keys
    _edit(tmp_path / "robots" / "mini" / "rb_kairos.urdf", "<robot", "<robot ")
    changed = {k for k, v in Pipeline(build_steps(study), tmp_path / "out").keys.items() if keys[k] != v}
    assert {k for k in changed if not k.startswith("verify/")} == {
        f"{k}/{m}-s{s}" for k in ("train", "evaluate", "states") for m in ("e2e", "slow") for s in (0, 1, 2)
    } | {"report"}


def test_a_profile_builds_on_another_profile_file_and_maps_a_method_to_a_curriculum_file(tmp_path):
    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "mine.toml").write_text('name = "mine"\n' + CURRICULA["tol"])
    (tmp_path / "base" / "common.toml").write_text(
        'base = "quick"\ntrain_seeds = [4]\nmethods = ["e2e", "tol"]\n[curricula]\ntol = "mine.toml"\n')
    (tmp_path / "study.toml").write_text('base = "base/common.toml"\neval_episodes = 7\n')
    study = load_profile(tmp_path / "study.toml")
    assert (study.name, study.train_seeds, study.eval_episodes, study.methods) == ("study", (4,), 7, ("e2e", "tol"))
    assert study.curriculum("tol") == "mine" and study.file_of("curriculum", "mine") == str(tmp_path / "base" / "mine.toml")
    train = {s.id: s for s in build_steps(study) if s.id.startswith("train/")}
    assert train["train/tol-s4"].config["curriculum"] == "mine"
    assert dict(train["train/tol-s4"].inputs)["curriculum:mine"] == str(tmp_path / "base" / "mine.toml")
    # A method the study drops takes its curriculum and file with it.
    (tmp_path / "e2e-only.toml").write_text('base = "base/common.toml"\nmethods = ["e2e"]\n')
    e2e = load_profile(tmp_path / "e2e-only.toml")
    assert (e2e.curricula, e2e.files, e2e.as_dict()["train_seeds"]) == ((), (), (4,))
