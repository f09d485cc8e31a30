"""The paper's Theta0 as printed (index form) beside the by-meaning properties, and the 0/1-flag estimate."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

import safenav_recipes.verification as V
from safenav.preset import PAPER, RELEASED
from safenav_recipes.verification.flags import KINDS, admitted_kinds, flag_valid_rates, flag_valid_samples
from safenav_recipes.verification.index_form import (
    LITERAL_FILE,
    compile_index_property,
    describe_inputs,
    every_allowed_above,
    is_index_form,
    load_index_properties,
)

ROOT = Path(__file__).resolve().parents[1]

# The paper's statement of Theta0 (section "Formal verification"), character for character.
PAPER_THETA0 = (r"x_0, ..., x_8 \in [0, 1] \land x_9, ..., x_{18} \in \mathcal{D} \land x_{19}, ..., x_{50} "
                r"\in [0, 1] \Rightarrow [y_3, y_4] < [y_0, y_1, y_2], where\; \mathcal{D} = [0, 0.25)")


def _paper_statement() -> tuple[list[tuple[int, int, float, float]], tuple[int, ...], tuple[int, ...]]:
    """(first, last, lower, upper) ranges and the output lists, parsed from the paper's own text."""
    premise, conclusion = PAPER_THETA0.split(r"\Rightarrow")
    d = re.search(r"\\mathcal\{D\} = \[([\d.]+), ([\d.]+)\)", conclusion)
    ranges = []
    for first, last, dom in re.findall(r"x_\{?(\d+)\}?, \.\.\., x_\{?(\d+)\}? \\in (\[0, 1\]|\\mathcal\{D\})", premise):
        lo, hi = (0.0, 1.0) if dom == "[0, 1]" else (float(d.group(1)), float(d.group(2)))
        ranges.append((int(first), int(last), lo, hi))
    left, right = re.search(r"\[([^\]]*)\] < \[([^\]]*)\]", conclusion).groups()
    return ranges, tuple(int(i) for i in re.findall(r"y_(\d)", right)), tuple(int(i) for i in re.findall(r"y_(\d)", left))


def test_the_literal_file_is_the_papers_statement():
    ranges, allowed, forbidden = _paper_statement()
    assert ranges == [(0, 8, 0.0, 1.0), (9, 18, 0.0, 0.25), (19, 50, 0.0, 1.0)] and allowed == (0, 1, 2)
    (prop,) = load_index_properties()
    assert [(r.first, r.last, r.lower, r.upper) for r in prop.inputs] == ranges
    assert (prop.allowed, prop.forbidden) == (allowed, forbidden)
    assert is_index_form(LITERAL_FILE) and not is_index_form(V.DEFAULT_FILE)


def test_literal_theta0_on_the_build_layout():
    """x9..x18 of the released observation in [0, 0.25), every other input over its whole range."""
    p = compile_index_property(load_index_properties()[0], RELEASED)
    assert p.prove_notation() == "[y3,y4] < [y0,y1,y2]"
    lo, hi = RELEASED.sensor.obs_bounds()
    for i in range(53):
        assert p.lower[i] == lo[i] and p.upper[i] == (0.25 if 9 <= i <= 18 else hi[i]), i
    assert p.lower[51] == -1.0 and p.upper[52] == pytest.approx(48 * 2 ** 0.5 / 25)  # the target: whatever it is
    # In the build's order these are not the left rays, and y3, y4 are not the left actions.
    assert [RELEASED.actions[j].name for j in p.forbidden_idx] == ["strafe_left", "turn_right"]
    assert [RELEASED.actions[j].name for j in p.allowed_idx] == ["forward", "backward", "strafe_right"]
    assert describe_inputs(RELEASED, [9, 14, 18]) == ["x9: wall-hit flag of beam 3 (-45.0 deg)",
                                                      "x14: range of beam 4 (+45.0 deg)",
                                                      "x18: wall-hit flag of beam 6 (+67.5 deg)"]
    meaning = V.compile_properties(RELEASED, ["Theta0"])[0]
    assert meaning.prove_notation() == "[y3,y5] < [y0,y2,y4]" and meaning.upper != p.upper


def test_on_the_paper_preset_both_readings_coincide():
    literal = compile_index_property(load_index_properties()[0], PAPER)
    meaning = V.compile_properties(PAPER, ["Theta0"])[0]
    assert (literal.lower, literal.upper) == (meaning.lower, meaning.upper)
    assert (literal.allowed_idx, literal.forbidden_idx) == (meaning.allowed_idx, meaning.forbidden_idx)


@pytest.mark.parametrize("body, needle", [
    ("[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\ninputs=[{first=0,last=3,lower=0.0,upper=0.2},"
     "{first=3,last=4,lower=0.0,upper=0.2}]\n", "input ranges overlap"),
    ("[[property]]\nname='a'\nallowed=[0]\nforbidden=[0]\ninputs=[{first=0,last=3,lower=0.0,upper=0.2}]\n",
     "both allowed and forbidden"),
    ("[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\ninputs=[{first=0,last=3,lower=0.3,upper=0.2}]\n",
     "need lower < upper"),
    ("[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\nnear=['left']\ninputs=[{first=0,last=3,lower=0.0,upper=0.2}]\n",
     "unknown keys ['near']"),
    ("threshold=0.25\n[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\ninputs=[{first=0,last=3,lower=0.0,upper=0.2}]\n",
     "only [[property]] tables"),
])
def test_index_file_validation_names_the_field(tmp_path, body, needle):
    f = tmp_path / "p.toml"
    f.write_text(body)
    with pytest.raises(V.VerificationInputError, match=re.escape(needle)) as e:
        load_index_properties(f)
    assert str(f) in str(e.value)


def test_compiling_checks_the_layout(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[[property]]\nname='a'\nallowed=[0]\nforbidden=[6]\ninputs=[{first=0,last=3,lower=0.0,upper=0.2}]\n")
    with pytest.raises(V.VerificationInputError, match=r"outputs \[6\] beyond the 6 actions"):
        compile_index_property(load_index_properties(f)[0], RELEASED)
    f.write_text("[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\ninputs=[{first=51,last=51,lower=-2.0,upper=0.0}]\n")
    with pytest.raises(V.VerificationInputError, match=r"x51 in \[-2.0, 0.0\] leaves the layout's range"):
        compile_index_property(load_index_properties(f)[0], RELEASED)
    f.write_text("[[property]]\nname='a'\nallowed=[0]\nforbidden=[1]\ninputs=[{first=50,last=53,lower=0.0,upper=0.2}]\n")
    with pytest.raises(V.VerificationInputError, match="input x53 beyond the 53 inputs"):
        compile_index_property(load_index_properties(f)[0], PAPER)


def test_the_strict_comparison_is_every_allowed_above_every_forbidden():
    p = compile_index_property(load_index_properties()[0], RELEASED)
    strict = every_allowed_above(p)
    y = torch.randn(4000, 6)

    class Identity:  # outputs = inputs: the unsafe test on y itself
        def __call__(self, x):
            return torch.as_tensor(x, dtype=torch.float32)

    net = Identity()
    strict_unsafe = V.sample_violations(net, strict, y)
    max_unsafe = V.sample_violations(net, p, y)
    assert np.array_equal(strict_unsafe, (y[:, [3, 4]].amax(1) >= y[:, [0, 1, 2]].amin(1)).numpy())
    assert np.array_equal(max_unsafe, (y[:, [3, 4]].amax(1) >= y[:, [0, 1, 2]].amax(1)).numpy())
    assert strict_unsafe[max_unsafe].all() and strict_unsafe.sum() > max_unsafe.sum()


def test_flag_samples_are_valid_combinations_inside_the_box():
    p = compile_index_property(load_index_properties()[0], RELEASED)
    lo, hi = (np.asarray(b) for b in (p.lower, p.upper))
    # x9..x18 in [0, 0.25): rays 3, 4, 5 can only hit an obstacle; ray 6's wall flag is 0.
    assert [admitted_kinds(lo, hi, r) for r in (0, 3, 4, 5, 6)] == [[0, 1, 2], [2], [2], [2], [1, 2]]
    x = flag_valid_samples(p, RELEASED, 20_000, seed=3)
    assert np.array_equal(x, flag_valid_samples(p, RELEASED, 20_000, seed=3))
    assert ((x >= np.float32(lo)) & (x <= np.float32(hi))).all()
    rays = x[:, :51].reshape(-1, 17, 3)
    pairs = {tuple(v) for v in rays[:, :, :2].reshape(-1, 2).tolist()}
    assert pairs == {tuple(k) for k in KINDS}
    assert (rays[:, :, 2][rays[:, :, 1] == 1] == 1.0).all()  # nothing hit reads the full range
    assert (rays[:, :, 2][rays[:, :, 1] == 0] < 1.0).all()
    # Each admitted kind about equally often: ray 6 is half no-hit, half obstacle.
    assert abs((rays[:, 6, 1] == 1).mean() - 0.5) < 0.02


def test_no_flags_in_a_one_value_layout():
    p = V.compile_properties(PAPER, ["Theta0"])[0]
    with pytest.raises(V.VerificationInputError, match="has no hit flags"):
        flag_valid_samples(p, PAPER, 10)


def test_real_estimates_on_the_authors_tol_network():
    """The committed readings of authors:tol are reproduced by a fresh, smaller estimate."""
    net = V.load_network("authors:tol")
    literal = compile_index_property(load_index_properties()[0], RELEASED)
    meaning = V.compile_properties(RELEASED, ["Theta0"])[0]
    cfg = V.EstimateConfig(half_width=0.01, confidence=0.99, seed=7)
    box = V.violation_rates(net, [literal], cfg)[0]
    flags = flag_valid_rates(net, [literal, meaning], RELEASED, cfg)
    again = flag_valid_rates(net, [literal, meaning], RELEASED, cfg)
    assert [(e.violations, e.samples) for e in again] == [(e.violations, e.samples) for e in flags]
    # Direct check of the flag estimate: the same inputs through the network, counted by hand.
    x = flag_valid_samples(literal, RELEASED, 5000, seed=1)
    y = net(torch.as_tensor(x))
    by_hand = (y[:, [3, 4]].amax(1) >= y[:, [0, 1, 2]].amax(1)).float().mean().item()
    assert by_hand == pytest.approx(V.sample_violations(net, literal, x).mean())
    committed = json.loads((ROOT / "results" / "released" / "verify" / "authors-tol-readings.json").read_text())
    rows = {(r["property"], r["reading"], r["inputs"], r["comparison"]): r for r in committed["rows"]}
    for est, key in ((box, ("Theta0-literal", "literal", "box", "max")),
                     (flags[0], ("Theta0-literal", "literal", "flags", "max")),
                     (flags[1], ("Theta0", "meaning", "flags", "max"))):
        assert est.low <= rows[key]["estimate"] <= est.high, (key, est, rows[key]["estimate"])
    # The literal Theta0 is a different property on this network: far from the by-meaning one.
    meaning_box = V.violation_rates(net, [meaning], cfg)[0]
    assert box.low > meaning_box.high


def test_cli_verifies_the_literal_file_and_refuses_it_for_realizable_states(tmp_path):
    import subprocess
    import sys

    base = [sys.executable, "-m", "safenav_artifact.cli", "verify", "--model", "authors:ft",
            "--properties-file", str(LITERAL_FILE), "--theta", "all"]
    done = subprocess.run([*base, "--mode", "estimate", "--half-width", "0.02", "--json",
                           "--write-vnnlib", str(tmp_path / "v")], capture_output=True, text=True, check=True)
    (row,) = json.loads(done.stdout)["properties"]
    assert row["name"] == "Theta0-literal" and row["prove_form"] == "[y3,y4] < [y0,y1,y2]"
    back = V.read_vnnlib(tmp_path / "v" / "Theta0-literal.vnnlib")
    assert back.upper == compile_index_property(load_index_properties()[0], RELEASED).upper
    bad = subprocess.run([*base, "--states", "realizable"], capture_output=True, text=True)
    assert bad.returncode == 2 and "needs properties by meaning" in bad.stderr


def test_the_released_results_are_cached_for_the_readings_steps():
    """The readings steps and the report are recorded in results/released: nothing there is pending."""
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.profiles import RELEASED as RELEASED_PROFILE
    from safenav_artifact.steps import build_steps

    steps = build_steps(RELEASED_PROFILE)
    assert [s.id for s in steps if s.id.startswith("readings/")] == [
        "readings/authors-e2e", "readings/authors-tol", "readings/authors-ft"]
    assert Pipeline(steps, ROOT / "results" / "released").pending() == []
