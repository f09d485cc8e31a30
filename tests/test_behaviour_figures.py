"""The report's behaviour figures on a small real results folder: crash maps from the recorded final poses,
path figures whose episodes are the same for every method, colours from one palette."""

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from safenav.preset import PAPER
from safenav_artifact.report.data import FolderResults, read_eval_summary
from safenav_artifact.report.figures import (
    PALETTE,
    conditions,
    crash_maps,
    path_episodes,
    path_figures,
)
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import EvalConfig, evaluate, relabel, write_results
from safenav_recipes.evaluation.rollout import FINAL_POSE
from safenav_recipes.policy import mlp

ROOT = Path(__file__).resolve().parents[1]
ROOM, EPISODES = "envTest3", 8


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    config = EvalConfig(rooms=(ROOM,), seeds=(0,), episodes=EPISODES, num_envs=4, workers=1)
    for i, method in enumerate(("e2e", "tol")):
        ckpt = out / "runs" / f"{method}-s0" / "best.pt"
        ckpt.parent.mkdir(parents=True)
        torch.manual_seed(20 + i)
        save_checkpoint(ckpt, actor=mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions), critic=None,
                        meta={"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                              "hidden": list(PAPER.hidden_layers)})
        result = relabel(evaluate([str(ckpt)], config), {str(ckpt): str(ckpt.relative_to(out))})
        write_results(result, out / "eval" / f"{method}-s0")
    profile = {"name": "small", "methods": ["e2e", "tol"], "train_seeds": [0], "eval_rooms": [ROOM],
               "eval_seeds": [0], "eval_episodes": EPISODES}
    runs = ["e2e-s0", "tol-s0"]
    return FolderResults(out=out, profile=profile, curves={}, evals={r: read_eval_summary(out, r) for r in runs},
                         verify={}, records=[], reference={})


def test_path_figure_episodes_are_the_same_for_every_method(folder):
    made = path_figures(folder)
    assert [m["room"] for m in made] == [ROOM] and (folder.out / made[0]["file"]).is_file()
    data = json.loads((folder.out / "figures" / "paths.json").read_text())
    want = path_episodes(ROOM, 0, EPISODES)
    assert want and made[0]["episodes"] == want
    for run in ("e2e-s0", "tol-s0"):
        traces = data[run]["rooms"][ROOM]["traces"]
        assert [t["episode"] for t in traces] == want
        rows = {r["episode"]: r for r in pq.read_table(folder.out / "eval" / run / "episodes.parquet").to_pylist()}
        for t in traces:  # the traced path starts at the episode's start and ends at its recorded final pose
            r = rows[t["episode"]]
            assert t["outcome"] == r["outcome"] and t["steps"] == r["steps"] == len(t["xy"]) - 1
            assert np.allclose(t["xy"][0], (r["start_x"], r["start_y"]), atol=5e-4)
            assert np.allclose(t["xy"][-1], (r["final_x"], r["final_y"]), atol=5e-4)
    before = (folder.out / "figures" / "paths.json").read_bytes()
    path_figures(folder)  # traced once: a second report reads them back
    assert (folder.out / "figures" / "paths.json").read_bytes() == before


def test_crash_map_dots_are_the_collision_episodes_final_positions(folder, tmp_path):
    made = crash_maps(folder)
    assert made and (folder.out / made[0]["file"]).is_file()
    for cond in conditions(folder):
        t = pq.read_table(folder.out / "eval" / cond.runs[0] / "episodes.parquet").to_pylist()
        assert made[0]["collisions"][cond.label] == sum(r["outcome"] == "collision" for r in t)
        assert made[0]["episodes"][cond.label] == len(t)
    # An evaluation written before final poses were recorded: no crash maps, nothing drawn from guesses.
    path = folder.out / "eval" / "tol-s0" / "episodes.parquet"
    table = pq.read_table(path)
    pq.write_table(table.drop_columns(list(FINAL_POSE)), path)
    try:
        assert crash_maps(folder) is None
    finally:
        pq.write_table(table, path)


def test_colours_come_from_one_palette_over_the_folders_conditions(folder):
    cs = conditions(folder)
    assert [c.key for c in cs] == ["e2e", "tol"] and [c.color for c in cs] == list(PALETTE[:2])
    five = FolderResults(out=folder.out, profile={**folder.profile, "methods": ["a", "b", "c", "d", "e"]},
                         curves={}, evals={}, verify={}, records=[], reference={})
    assert len({c.color for c in conditions(five)}) == 5


def test_the_summary_shows_e2e_and_tol_crashes_of_the_folder_with_most_seeds(tmp_path):
    """SUMMARY.md's crash maps read the committed quick folder's final poses; a folder without them is passed over."""
    from safenav_artifact.report.summary_crashes import crash_figure, crash_section

    quick = ROOT / "results" / "quick"
    made = crash_figure(tmp_path, [quick])
    assert made["rooms"] == ["envTest1", "envTest2", "envTest3", "envTest4", "envTest5"]
    assert [r["label"].split()[0] for r in made["rows"]] == ["E2E", "ToL"]
    for row, run in zip(made["rows"], ("e2e", "tol"), strict=True):
        want = sum(r["outcome"] == "collision" and r["room"] == "envTest1" for s in (0, 1, 2)
                   for r in pq.read_table(quick / "eval" / f"{run}-s{s}" / "episodes.parquet").to_pylist())
        assert row["rooms"]["envTest1"]["collisions"] == want
    lines = crash_section(tmp_path, [quick])
    assert "![crash maps](summary_crashes.png)" in lines and (tmp_path / "summary_crashes.png").stat().st_size > 50_000
    # A folder one of whose evaluations was written before final poses were recorded.
    old = tmp_path / "old"
    shutil.copytree(quick, old, ignore=shutil.ignore_patterns("figures", "videos"))
    assert crash_section(tmp_path / "copy", [old]) != []  # the copy itself has them
    path = old / "eval" / "tol-s1" / "episodes.parquet"
    pq.write_table(pq.read_table(path).drop_columns(list(FINAL_POSE)), path)
    assert crash_section(tmp_path / "none", [old]) == []
