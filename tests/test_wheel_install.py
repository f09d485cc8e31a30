"""A wheel install works: built from the packages alone, installed into a fresh venv, run from outside the repo.

The venv sees the test interpreter's installed dependencies through a .pth file, never the source tree, so
every room, robot, curriculum, property file and network the commands read must be the wheel's package data.
"""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import setuptools

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("envs", "recipes", "artifact")
pytestmark = pytest.mark.install


def _run(args: list, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "ARTIFACT_CODE_VERSION")}
    env["WANDB_MODE"] = "disabled"
    r = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{args} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


def _build_wheel(tmp: Path) -> Path:
    # Build from a copy of the sources: a build inside the checkout would leave build/ there, and a stale
    # build/lib could put files into the wheel that the packages no longer have.
    src = tmp / "src"
    for name in SOURCES:
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    # Offline when this interpreter can build wheels itself (setuptools >= 70.1, or the wheel package);
    # otherwise pip fetches the build requirements as it does for `pip install -e .`.
    own = importlib.util.find_spec("wheel") is not None or tuple(
        int(p) for p in setuptools.__version__.split(".")[:2]) >= (70, 1)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", *(["--no-build-isolation"] if own else []),
          "-w", tmp / "dist", src], cwd=tmp, timeout=300)
    (wheel,) = (tmp / "dist").glob("safenav_artifact-*.whl")
    return wheel


def _venv_with(wheel: Path, tmp: Path) -> Path:
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], cwd=tmp).stdout.strip())
    # The dependencies: this interpreter's site-packages directories (a .pth line adds a directory; the .pth
    # files inside it, such as an editable install's finder, are not run), none inside the source packages.
    sources = [(ROOT / name).resolve() for name in SOURCES]
    deps = [p for p in sys.path if ("site-packages" in p or "dist-packages" in p) and Path(p).is_dir()
            and not any(Path(p).resolve().is_relative_to(s) for s in sources)]
    assert deps, sys.path
    (site / "zz_dependencies.pth").write_text("".join(f"{p}\n" for p in deps))
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
         cwd=tmp)
    return venv


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("wheel")
    venv = _venv_with(_build_wheel(tmp), tmp)
    cwd = tmp / "elsewhere"
    cwd.mkdir()
    return venv, cwd


def test_the_wheel_holds_every_data_file(installed):
    venv, _ = installed
    site = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    for rel in ["safenav/robots/rb_kairos/rb_kairos.urdf", "safenav/robots/rb_kairos/robot.toml",
                "safenav/robots/compact_base/robot.toml", "safenav_recipes/verification/properties/theta.toml",
                "safenav_recipes/authors_nets/LICENSE", "safenav_recipes/authors_nets/README.md"]:
        assert (site / rel).is_file(), rel
    for folder, pattern in [("safenav/rooms", "*.toml"), ("safenav/presets", "*.toml"),
                            ("safenav_recipes/curricula", "*.toml"),
                            ("safenav_recipes/authors_nets", "*.pth")]:
        shipped = sorted(p.name for p in (site / folder).glob(pattern))
        source = sorted(p.name for p in (ROOT / folder.replace("safenav_recipes", "recipes")
                                         .replace("safenav/", "envs/")).glob(pattern))
        assert shipped == source and shipped, folder


def test_installed_code_reads_its_package_data(installed):
    venv, cwd = installed
    probe = """
import json, gymnasium as gym, safenav, safenav_recipes, safenav_artifact
from safenav.robots import load_robot
from safenav_recipes.authors import load_authors_actor
from safenav_recipes.curriculum import load_curriculum
from safenav_recipes.verification import load_properties
env = gym.make("safenav:SafeNav/EnvTest2Released-v0")
obs, _ = env.reset(seed=0)
obs, *_ = env.step(0)
actor, meta = load_authors_actor("authors:tol")
print(json.dumps({
    "modules": [m.__file__ for m in (safenav, safenav_recipes, safenav_artifact)],
    "urdf": str(load_robot("compact_base").urdf_file()), "room": env.unwrapped.room.source, "obs": len(obs),
    "stages": len(load_curriculum("tol", profile="quick", frames_per_batch=100, n_hidden=3).stages),
    "properties": len(load_properties()), "actor_out": actor[-1].out_features}))
"""
    out = json.loads(_run([venv / "bin" / "python", "-c", probe], cwd=cwd).stdout.splitlines()[-1])
    site = str(venv.resolve())
    for path in out["modules"] + [out["urdf"], out["room"]]:
        assert Path(path).resolve().is_relative_to(site), path
    assert out["obs"] == 53 and out["properties"] == 5 and out["actor_out"] == 6 and out["stages"] >= 2


def test_artifact_envs_list_runs_from_the_wheel(installed):
    venv, cwd = installed
    listed = json.loads(_run([venv / "bin" / "artifact", "envs", "list", "--json"], cwd=cwd).stdout)
    assert list(listed.values()) == ["baseEnv", "intEnv", "finalEnv", "envTest1", "envTest2", "envTest3",
                                     "envTest4", "envTest5"]


def test_the_quick_report_rebuilds_from_the_wheel(installed):
    # Every step of the committed quick profile is done, so reproduce-all only writes its report again.
    venv, cwd = installed
    folder = cwd / "quick"
    shutil.copytree(ROOT / "results" / "quick", folder)
    (folder / "REPORT.md").unlink()
    _run([venv / "bin" / "artifact", "reproduce-all", "--profile", "quick", "--out", folder, "--no-compare"],
         cwd=cwd)
    assert (folder / "REPORT.md").read_bytes() == (ROOT / "results" / "quick" / "REPORT.md").read_bytes()
    assert json.loads((folder / "manifest.json").read_text())["code_version"] == "unknown"
