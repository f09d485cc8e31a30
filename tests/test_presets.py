"""Presets as data files: the shipped files load, a malformed file names its field, and a preset of one's
own (a file over a base) changes exactly what it sets, in a real world."""

from __future__ import annotations

import numpy as np
import pytest

from safenav.preset import PRESETS, PresetFileError, get_preset, load_preset, preset_names
from safenav.reward import step_reward
from safenav.room import get_room
from safenav.world import NavWorld


def test_the_shipped_presets_are_the_files():
    assert preset_names() == ["paper", "paper-normalised", "released"] == sorted(PRESETS)
    paper, released = PRESETS["paper"], PRESETS["released"]
    assert paper.sensor.n_beams == 51 and paper.sensor.obs_size == 53 and paper.max_steps == 1000
    assert paper.sensor.beam_angles_deg[9] == pytest.approx(63.53, abs=0.01)
    assert [a.name for a in paper.actions] == ["forward", "strafe_right", "turn_right", "strafe_left",
                                               "turn_left", "backward"]
    assert released.sensor.beam_angles_deg[-2:] == (-180.0, 180.0) and released.hidden_layers == (64, 64)
    assert released.progress_per_metre == pytest.approx(0.4) and not released.spheres_end_episode
    normalised = PRESETS["paper-normalised"]  # the paper's file over its base, the unit alone changed
    assert normalised.reward.progress_unit == "normalised" and normalised.actions == paper.actions
    assert normalised.sensor == paper.sensor and normalised.max_steps == paper.max_steps


@pytest.mark.parametrize(("text", "field"), [
    ('base = "paper"\nname = "x"\nmax_step = 10\n', "max_step: unknown field"),
    ('base = "paper"\nname = "x"\n[reward]\ncrash = "a lot"\n', "reward.crash: must be a number"),
    ('base = "paper"\nname = "x"\n[reward]\nprogress_unit = "foot"\n', "reward.progress_unit: must be one of"),
    ('base = "paper"\nname = "x"\n[sensor]\nbeams = 0\n', "sensor.beams: must be a beam count"),
    ('base = "paper"\nname = "x"\n[sensor]\nvalues_per_beam = 2\n', "sensor.values_per_beam"),
    ('base = "paper"\nname = "x"\nmax_steps = 0\n', "max_steps: must be a positive integer"),
    ('base = "paper"\nname = "x"\nhidden_layers = []\n', "hidden_layers: must be a list"),
    ('base = "paper"\nname = "x"\nrobot = "no_such_robot"\n', "robot: unknown robot"),
    ('base = "paper"\nname = "x"\n[[actions]]\nname = "go"\nspeed = 1.0\n', "actions[0].speed: unknown field"),
    ('base = "paper"\nname = "x"\n[[actions]]\nname = "go"\n[[actions]]\nname = "go"\n', "actions: names must differ"),
    ('name = "x"\n', "sensor: missing table"),
    ('base = "nowhere.toml"\nname = "x"\n', "no such preset file"),
    ('name = "x"\nbroken = [\n', "cannot read the preset file"),
])
def test_a_malformed_preset_file_names_the_file_and_the_field(tmp_path, text, field):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(PresetFileError) as e:
        load_preset(path)
    assert str(path) in str(e.value) or "nowhere.toml" in str(e.value)
    assert field in str(e.value)


def test_an_unknown_preset_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="unknown preset 'papers'.*'paper-normalised'"):
        get_preset("papers")


def test_a_preset_file_of_ones_own_changes_the_reward_of_a_real_world(tmp_path):
    path = tmp_path / "harsh.toml"
    path.write_text('base = "paper"\nname = "harsh"\n[reward]\ncrash = -500.0\nprogress_scale = 20.0\n')
    harsh, paper = get_preset(str(path)), PRESETS["paper"]
    assert harsh.name == "harsh" and harsh.reward.crash == -500.0 and harsh.reward.reach == paper.reward.reach
    worlds = [NavWorld([get_room("finalEnv")], p) for p in (paper, harsh)]
    rewards = []
    for world in worlds:
        world.reset_slots(np.array([0]), rngs=[np.random.default_rng(3)])
        rewards.append([float(world.step(np.array([0])).reward[0]) for _ in range(5)])
    # The same episode (the reward does not act on the dynamics), the progress term twice as large.
    assert rewards[1] == pytest.approx([2 * r for r in rewards[0]], rel=1e-6) and rewards[0][0] != 0.0


def test_the_reward_function_reads_its_terms_from_the_preset():
    paper, released = PRESETS["paper"], PRESETS["released"]
    success, collision = np.array([True, False, False]), np.array([False, True, False])
    old, new = np.array([5.0, 5.0, 5.0]), np.array([4.0, 4.0, 4.0])
    assert step_reward(paper, success, collision, old, new).tolist() == [300.0, -100.0, 10.0]
    assert step_reward(released, success, collision, old, new).tolist() == pytest.approx([100.0, -30.0, 0.4])
