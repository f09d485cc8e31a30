"""The steps of `artifact reproduce-all`: train, evaluate, verify, report.

Each function takes its step's configuration (JSON), the output folder and, where the
step reads data files, their paths by label (`inputs`: the study's own files or the
shipped ones; safenav_artifact.inputs), does its work through the recipes' own APIs
(the same code the recipe scripts run),
writes its files under the output folder and returns a small dict of outputs
that the pipeline stores in the step's record.
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from safenav_recipes.records import without_defaults

from . import inputs as I
from .layout import REFERENCE_METHODS, ResultsDir, parse_run_name, reference_model, reference_run, run_name
from .pipeline import Step
from .profiles import Profile
from .tracking import log_step_summary, pipeline_group

__all__ = ["REFERENCE_METHODS", "build_steps", "parse_run_name", "run_name"]  # the names once defined here


def build_steps(profile: Profile) -> list[Step]:
    """The pipeline of one profile: every method x seed trained, each evaluated and verified, then the report.

    Step configurations name the study's items (methods, rooms, robot, property file) by name, with the added
    fields at their defaults left out (safenav_recipes.records), so the committed records keep their keys; the
    files behind the names are each step's inputs."""
    files = _Files(profile)
    prefixes = _shared_prefixes(profile, files) if profile.shared_prefixes else {}
    steps: list[Step] = []
    for method in profile.methods:
        curriculum = profile.curriculum(method)
        for seed in profile.train_seeds:
            name = run_name(method, seed)
            train = without_defaults({
                "method": method, "seed": seed, "profile": profile.train_profile, "preset": profile.preset,
                "learner": profile.learner, "curriculum": None if curriculum == method else curriculum,
                "robot": profile.robot}, "train")
            after: tuple[str, ...] = ()
            if method in prefixes:
                source, stages = prefixes[method]
                train["prefix"] = {"run": run_name(source, seed), "stages": stages}
                after = (f"train/{run_name(source, seed)}",)  # its stages are fixed by this run's own config
            steps.append(Step(f"train/{name}", "safenav_artifact.steps:train_step", train, after=after,
                              kind="remote", inputs=files.training(curriculum)))
            evaluation = without_defaults({
                "run": name, "model": profile.eval_model, "rooms": list(profile.eval_rooms),
                "eval_seeds": list(profile.eval_seeds), "episodes": profile.eval_episodes, "robot": profile.robot,
            }, "evaluate")
            steps.append(Step(f"evaluate/{name}", "safenav_artifact.steps:evaluate_step", evaluation,
                              deps=(f"train/{name}",), kind="remote", inputs=files.evaluation()))
            for model in profile.also_evaluate:  # the same rooms, seeds and episodes, another checkpoint
                steps.append(Step(f"evaluate-{model}/{name}", "safenav_artifact.steps:evaluate_alongside_step",
                                  {**evaluation, "model": model}, deps=(f"train/{name}",), kind="remote",
                                  inputs=files.evaluation()))
            if seed not in profile.verified_seeds:
                continue
            steps.append(Step(f"verify/{name}", "safenav_artifact.steps:verify_step", without_defaults({
                "run": name, "models": profile.verify_models, "half_width": profile.verify_half_width,
                "confidence": profile.verify_confidence, "bracket_boxes": profile.bracket_boxes,
                "estimate_seed": 0, "properties": profile.properties,
            }, "verify"), deps=(f"train/{name}",), kind="remote", inputs=files.verification()))
            steps.append(_states_step(profile, files, name, {"models": profile.verify_models}, (f"train/{name}",)))
    if profile.reference_policies:
        for method in REFERENCE_METHODS:
            name, model = reference_run(method), reference_model(method)
            net = (I.shipped_input("network", name),)
            steps.append(Step(f"evaluate/{name}", "safenav_artifact.steps:evaluate_step", without_defaults({
                "run": name, "model": model, "rooms": list(profile.eval_rooms),
                "eval_seeds": list(profile.eval_seeds), "episodes": profile.eval_episodes, "robot": profile.robot,
            }, "evaluate"), kind="remote", inputs=files.evaluation() + net))
            steps.append(Step(f"verify/{name}", "safenav_artifact.steps:verify_step", without_defaults({
                "run": name, "model": model, "models": 1, "half_width": profile.verify_half_width,
                "confidence": profile.verify_confidence, "bracket_boxes": profile.bracket_boxes,
                "estimate_seed": 0, "properties": profile.properties}, "verify"), kind="remote",
                inputs=files.verification() + net))
            steps.append(_states_step(profile, files, name, {"model": model, "models": 1}, (), net))
            steps.append(_readings_step(profile, files, name, model, net))
    every = tuple(s.id for s in steps)
    steps.append(Step("report", "safenav_artifact.steps:report_step", {"profile": profile.as_dict()}, deps=every,
                      inputs=files.verification()))
    return steps


class _Files:
    """The input files of a profile's steps, as (label, path): the study's own where it names them, else shipped."""

    def __init__(self, profile: Profile):
        self.profile = profile
        self.robot = profile.robot or I.preset_robot(profile.preset)

    def _of(self, kind: str, name: str) -> tuple[str, str]:
        own = self.profile.file_of(kind, name)
        return (f"{kind}:{name}", own) if own is not None else I.shipped_input(kind, name)

    def robot_files(self) -> tuple[tuple[str, str], ...]:
        return I.robot_inputs(self.robot, self.profile.file_of("robot", self.robot))

    def training(self, curriculum: str) -> tuple[tuple[str, str], ...]:
        """The curriculum, its stages' rooms and the robot."""
        label, path = self._of("curriculum", curriculum)
        return ((label, path), *I.curriculum_room_inputs(path), *self.robot_files())

    def evaluation(self) -> tuple[tuple[str, str], ...]:
        """The test rooms and the robot."""
        return (*(self._of("room", r) for r in self.profile.eval_rooms), *self.robot_files())

    def verification(self) -> tuple[tuple[str, str], ...]:
        """The property file."""
        return (self._of("properties", self.profile.properties or I.DEFAULT_PROPERTIES),)


def _shared_prefixes(profile: Profile, files: _Files) -> dict[str, tuple[str, int]]:
    """method -> (the earlier method whose run it starts from, the stages they share), for each method of
    `profile.prefix_methods` that shares leading stages with an earlier one (the longest such prefix; the first
    method on ties)."""
    from safenav.preset import get_preset
    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.shared_prefix import shared_stages
    from safenav_recipes.train_config import TrainConfig

    cfg = replace(TrainConfig(), **learner_overrides(profile.learner))
    n_hidden = len(get_preset(profile.preset).hidden_layers)
    curricula = {m: load_curriculum(files._of("curriculum", profile.curriculum(m))[1], profile=profile.train_profile,
                                    frames_per_batch=cfg.frames_per_batch, n_hidden=n_hidden)
                 for m in profile.methods}
    out = {}
    for i, method in enumerate(profile.methods):
        if method not in profile.prefix_methods:
            continue
        shared = [(shared_stages(curricula[m], curricula[method], cfg), -j, m)
                  for j, m in enumerate(profile.methods[:i])]
        best = max(shared, default=(0, 0, None))
        if best[0] > 0:
            out[method] = (best[2], best[0])
    return out


def _states_step(profile: Profile, files: _Files, run: str, which: dict[str, Any], deps: tuple[str, ...],
                 extra: tuple[tuple[str, str], ...] = ()) -> Step:
    """Violation rates over realizable states and local certificates: a step of its own, so that the box
    verification's records (and their keys) stay as they were."""
    return Step(f"states/{run}", "safenav_artifact.steps:states_step", without_defaults({
        "run": run, **which, "confidence": profile.verify_confidence, "rooms": list(profile.eval_rooms),
        "realizable_states": profile.realizable_states, "certify_states": profile.certify_states,
        "realizable_seed": 0, "robot": profile.robot, "properties": profile.properties}, "states"),
        deps=deps, kind="remote", inputs=files.evaluation() + files.verification() + extra)


def _readings_step(profile: Profile, files: _Files, run: str, model: str,
                   extra: tuple[tuple[str, str], ...]) -> Step:
    """The paper's Theta0 as printed (its indices on the network's own layout) and every property with the
    hit flags at their 0/1 values: a step of its own, beside the box verification, whose record it leaves as it was."""
    from safenav_recipes.verification.index_form import load_index_properties

    return Step(f"readings/{run}", "safenav_artifact.steps:readings_step", without_defaults({
        "run": run, "model": model, "literal": [p.as_dict() for p in load_index_properties()],
        "half_width": profile.verify_half_width, "confidence": profile.verify_confidence,
        "estimate_seed": 0, "properties": profile.properties}, "readings"), kind="remote",
        inputs=files.verification() + extra)


def _given(inputs: dict[str, str] | None, kind: str, name: str) -> str:
    """What a loader takes for an item: its name where the step reads the shipped file, else the study's file."""
    path = (inputs or {}).get(f"{kind}:{name}")
    return name if path is None or path == I.shipped_input(kind, name)[1] else path


# -- train ----------------------------------------------------------------------


def _robot(config: dict[str, Any], inputs: dict[str, str] | None) -> str | None:
    """The robot a step's loaders take: None (the preset's), a shipped robot's name, or the study's folder."""
    name = config.get("robot")
    if name is None:
        return None
    for label, path in (inputs or {}).items():
        if label.startswith(f"robot:{name}/"):
            folder = Path(path).parents[len(Path(label.split("/", 1)[1]).parts) - 1]
            return name if folder == Path(str(I.shipped_robot(name))) else str(folder)
    return name


def train_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    from safenav.preset import get_preset
    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.run_dir import config_hash
    from safenav_recipes.train import TrainConfig, train

    run = ResultsDir(out).run(run_name(config["method"], config["seed"]))
    curriculum_name = config.get("curriculum", config["method"])
    robot = _robot(config, inputs)
    # `out` relative to the results folder: the run's config and checkpoints hold no path of this machine.
    cfg = replace(TrainConfig(), **learner_overrides(config.get("learner", "artifact")),
                  method=_given(inputs, "curriculum", curriculum_name), seed=config["seed"],
                  profile=config["profile"], preset=config.get("preset", "paper"),
                  out=str(run.path.relative_to(out)), **({} if robot is None else {"robot": robot}))
    curriculum = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                                 n_hidden=len(get_preset(cfg.preset).hidden_layers))
    wanted = config_hash(cfg, curriculum)
    run.discard_if_stale(wanted)  # a run of an older configuration: this pipeline's own cache, stale
    prefix = config.get("prefix")
    if prefix is not None and not run.last.exists():
        from safenav_recipes.shared_prefix import start_from_prefix

        run_info = {**asdict(cfg), "config_hash": wanted, "curriculum": curriculum.as_dict()}
        with run.lock():
            start_from_prefix(ResultsDir(out).run(prefix["run"]), run, prefix["stages"], run_info, curriculum)
    summary = train(cfg, resume=True, quiet=True, root=out, group=pipeline_group(out, config["method"]))
    return {"run_dir": str(run.path.relative_to(out)), "config_hash": wanted, "steps": summary.get("steps"),
            "final": summary.get("final"), "wall_s": summary.get("wall_s"),
            **({} if prefix is None else {"prefix": prefix})}


def _model_paths(out: Path, config: dict[str, Any], k: int) -> list[Path | str]:
    """What a step tests: a run's k best checkpoints, a named checkpoint, or a reference network's name."""
    model = config.get("model", "best")
    if model.startswith("authors:"):
        return [model]
    run = ResultsDir(out).run(config["run"])
    return run.best(k) if model == "best" else [run.checkpoint(model)]


def _rooms(config: dict[str, Any], inputs: dict[str, str] | None) -> list[str]:
    """The step's rooms as the world's loader takes them: shipped names, or the study's files."""
    return [_given(inputs, "room", r) for r in config["rooms"]]


# -- evaluate -------------------------------------------------------------------


def evaluate_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    """The run's eval_model in the test rooms: eval/<run>/."""
    return _evaluate(config, out, inputs, ResultsDir(out).eval_dir(config["run"]))


def evaluate_alongside_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None
                            ) -> dict[str, Any]:
    """A further checkpoint of the run (profile also_evaluate) in the same rooms and episodes: eval-<model>/<run>/.

    A checkpoint the run never saved (the authors' rule saves only once its threshold is met) is written as
    a summary without rows that says so, so the report can tell "none saved" from "not evaluated"."""
    from safenav_recipes.atomic import write_json

    layout = ResultsDir(out)
    target = layout.eval_dir(config["run"], config["model"])
    ckpt = _model_paths(out, config, 1)[0]
    if isinstance(ckpt, Path) and not ckpt.exists():
        write_json(target / "summary.json", {"model": config["model"], "saved": False, "summary": []})
        return {"saved": False, "files": {"summary": layout.relative(target / "summary.json")}}
    return {"saved": True, **_evaluate(config, out, inputs, target)}


def _evaluate(config: dict[str, Any], out: Path, inputs: dict[str, str] | None, target: Path) -> dict[str, Any]:
    from safenav_recipes.evaluation import EvalConfig, evaluate, relabel, write_results

    layout = ResultsDir(out)
    ckpt = _model_paths(out, config, 1)[0]
    rooms = _rooms(config, inputs)
    robot = _robot(config, inputs)
    cfg = EvalConfig(rooms=tuple(rooms), seeds=tuple(config["eval_seeds"]), episodes=config["episodes"], workers=1,
                     **({} if robot is None else {"robot": robot}))
    # Checkpoints named relative to the results folder: the files hold no path of this machine.
    names = {str(ckpt): layout.relative(ckpt)} if isinstance(ckpt, Path) else {}  # "authors:tol" stays
    result = _named_rooms(relabel(evaluate([str(ckpt)], cfg), names), dict(zip(rooms, config["rooms"], strict=True)))
    written = write_results(result, target)
    method, seed = parse_run_name(config["run"])
    metrics = {f"{row['room']}/{k}": row[k] for row in result.summary
               for k in ("success_rate", "collision_rate", "timeout_rate", "deviation_mean")}
    job = "evaluate" if target == layout.eval_dir(config["run"]) else f"evaluate-{config['model']}"
    log_step_summary(out, job, method, seed, config, metrics, group=pipeline_group(out, method))
    return {"files": {k: layout.relative(v) for k, v in written.items()}}


def _named_rooms(result, names: dict[str, str]):
    """The evaluation with each room given as a file named by its name, so its files hold no path."""
    import dataclasses

    import pyarrow as pa

    if all(k == v for k, v in names.items()):
        return result
    col = result.episodes.schema.get_field_index("room")
    renamed = pa.array([names.get(r, r) for r in result.episodes.column(col).to_pylist()], pa.string())
    return dataclasses.replace(
        result, episodes=result.episodes.set_column(col, "room", renamed),
        summary=[{**r, "room": names.get(r["room"], r["room"])} for r in result.summary],
        meta={**result.meta, "rooms": [names.get(r, r) for r in result.meta.get("rooms", [])]})


# -- verify ---------------------------------------------------------------------


def _property_file(config: dict[str, Any], inputs: dict[str, str] | None) -> str | None:
    """The property file a step verifies: None for the shipped default, else the file (the study's or shipped)."""
    name = config.get("properties")
    if name is None:
        return None
    return (inputs or {}).get(f"properties:{name}") or I.shipped_input("properties", name)[1]


def verify_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    import torch

    from safenav.preset import get_preset
    from safenav_recipes.atomic import write_json
    from safenav_recipes.checkpoint import load_actor
    from safenav_recipes.verification import (
        BracketConfig,
        EstimateConfig,
        certified_bracket,
        compile_properties,
        from_torch,
        violation_rates,
    )

    torch.set_num_threads(1)
    rows = []
    for path in _model_paths(out, config, config["models"]):
        actor, meta = load_actor(path)
        net = from_torch(actor)
        props = compile_properties(get_preset(meta["preset"]), path=_property_file(config, inputs))
        estimates = violation_rates(net, list(props), EstimateConfig(
            half_width=config["half_width"], confidence=config["confidence"], seed=config["estimate_seed"]))
        for prop, est in zip(props, estimates, strict=True):
            br = certified_bracket(net, prop, BracketConfig(time_budget=math.inf, max_boxes=config["bracket_boxes"]))
            rows.append({"model": Path(path).name, "step": meta.get("step"), "property": prop.name,
                         "estimate": est.rate, "estimate_low": est.low, "estimate_high": est.high,
                         "samples": est.samples, "bracket_lower": br.lower, "bracket_upper": br.upper,
                         "boxes": br.boxes})
    method, seed = parse_run_name(config["run"])
    metrics = {f"{p}/violation_rate": sum(r["estimate"] for r in rows if r["property"] == p)
               / max(1, sum(r["property"] == p for r in rows)) for p in {r["property"] for r in rows}}
    log_step_summary(out, "verify", method, seed, config, metrics, group=pipeline_group(out, method))
    layout = ResultsDir(out)
    target = layout.verify(config["run"])
    write_json(target, {"run": config["run"], "confidence": config["confidence"], "rows": rows})
    return {"file": layout.relative(target)}


def readings_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    """Two readings of the properties beside the box verification: the literal Theta0 (index form) over its
    box, with max(forbidden) < max(allowed) and with the stricter max(forbidden) < min(allowed); and the
    literal Theta0 and the by-meaning Theta0..Theta4 with the hit flags at valid 0/1 combinations."""
    import torch

    from safenav.preset import get_preset
    from safenav_recipes.atomic import write_json
    from safenav_recipes.checkpoint import load_actor
    from safenav_recipes.verification import EstimateConfig, compile_properties, from_torch, violation_rates
    from safenav_recipes.verification.flags import flag_valid_rates
    from safenav_recipes.verification.index_form import (
        IndexProperty,
        InputRange,
        compile_index_property,
        describe_inputs,
        every_allowed_above,
    )

    torch.set_num_threads(1)
    actor, meta = load_actor(config["model"])
    net, preset = from_torch(actor), get_preset(meta["preset"])
    literal = [compile_index_property(IndexProperty(d["name"], d["description"],
                                                    tuple(InputRange(*r) for r in d["inputs"]),
                                                    tuple(d["allowed"]), tuple(d["forbidden"])), preset)
               for d in config["literal"]]
    meaning = list(compile_properties(preset, path=_property_file(config, inputs)))
    cfg = EstimateConfig(half_width=config["half_width"], confidence=config["confidence"],
                         seed=config["estimate_seed"])
    rows = []

    def add(name: str, reading: str, inputs: str, comparison: str, est) -> None:
        rows.append({"property": name, "reading": reading, "inputs": inputs, "comparison": comparison,
                     "estimate": est.rate, "estimate_low": est.low, "estimate_high": est.high,
                     "samples": est.samples})

    box = violation_rates(net, [*literal, *(every_allowed_above(p) for p in literal)], cfg)
    for p, est in zip(literal, box[: len(literal)], strict=True):
        add(p.name, "literal", "box", "max", est)
    for p, est in zip(literal, box[len(literal):], strict=True):
        add(p.name, "literal", "box", "min", est)
    flags = flag_valid_rates(net, [*literal, *meaning], preset, cfg)
    for k, (p, est) in enumerate(zip([*literal, *meaning], flags, strict=True)):
        add(p.name, "literal" if k < len(literal) else "meaning", "flags", "max", est)
    domain = preset.sensor.obs_bounds()
    compiled = [{"name": p.name, "prove_form": p.prove_notation(),
                 "bounded": {f"x{i}": [p.lower[i], p.upper[i]] for i in range(len(p.lower))
                             if (p.lower[i], p.upper[i]) != (domain[0][i], domain[1][i])},
                 "inputs": describe_inputs(preset, [i for i in range(len(p.lower))
                                                    if (p.lower[i], p.upper[i]) != (domain[0][i], domain[1][i])]),
                 "allowed": [preset.actions[j].name for j in p.allowed_idx],
                 "forbidden": [preset.actions[j].name for j in p.forbidden_idx]} for p in literal]
    layout = ResultsDir(out)
    target = layout.readings(config["run"])
    write_json(target, {"run": config["run"], "model": config["model"], "preset": preset.name,
                        "confidence": config["confidence"], "literal": compiled, "rows": rows})
    return {"file": layout.relative(target)}


def states_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    """Per model and property: the violation rate over realizable states and the certified fractions."""
    import torch

    from safenav_recipes.atomic import write_json
    from safenav_recipes.checkpoint import load_actor
    from safenav_recipes.verification import compile_properties, from_torch

    torch.set_num_threads(1)
    rows = []
    state_sets: dict[str, Any] = {}  # per preset: every model of the run is judged on the same states
    for path in _model_paths(out, config, config["models"]):
        actor, meta = load_actor(path)
        net = from_torch(actor)
        from safenav.preset import get_preset

        props = compile_properties(get_preset(meta["preset"]), path=_property_file(config, inputs))
        for prop, row in zip(props, _realizable_rows(net, meta["preset"], config, inputs, state_sets), strict=True):
            rows.append({"model": Path(path).name, "property": prop.name, **row})
    method, seed = parse_run_name(config["run"])
    metrics = {f"{p}/realizable_violation_rate": float(sum(r["realizable"]["rate"] or 0.0 for r in rows
                                                          if r["property"] == p))
               / max(1, sum(r["property"] == p for r in rows)) for p in {r["property"] for r in rows}}
    log_step_summary(out, "states", method, seed, config, metrics, group=pipeline_group(out, method))
    layout = ResultsDir(out)
    target = layout.states(config["run"])
    write_json(target, {"run": config["run"], "confidence": config["confidence"], "rows": rows})
    return {"file": layout.relative(target)}


def _realizable_rows(net, preset_name: str, config: dict[str, Any], inputs: dict[str, str] | None,
                     state_sets: dict[str, Any]) -> list[dict]:
    """Per property (file order): the rate over realizable states and the certified fractions."""
    from safenav.preset import get_preset
    from safenav_recipes.verification import load_properties, over_states
    from safenav_recipes.verification import realizable as R

    if preset_name not in state_sets:
        robot = _robot(config, inputs)
        sampler = R.StateSampler(_rooms(config, inputs), get_preset(preset_name),
                                 **({} if robot is None else {"robot": robot}))
        state_sets[preset_name] = over_states.draw(load_properties(_property_file(config, inputs)), sampler,
                                                   R.SampleConfig(target=config["realizable_states"],
                                                                  seed=config["realizable_seed"]))
    out = []
    for m in over_states.measure(net, state_sets[preset_name], config["confidence"], config["certify_states"]):
        tot, summary = m.rates["total"], m.certificates
        out.append({
            "realizable": {k: tot[k] for k in ("states", "candidates", "violations", "rate", "low", "high",
                                               "argmax_rate", "forbidden_mass")},
            "realizable_rooms": {room: {k: r[k] for k in ("states", "violations", "rate")}
                                 for room, r in m.rates["rooms"].items()},
            "certified": {eps: c["fraction"] for eps, c in summary["certified"].items()},
            "certified_states": summary["states"],
            "radius_median": summary["radius_quantiles"]["0.5"],
        })
    return [_finite(r) for r in out]


def _finite(v):
    """NaN (no state, or no satisfied state) to None, so the file stays plain JSON."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    return None if isinstance(v, float) and not math.isfinite(v) else v


# -- report ---------------------------------------------------------------------


def report_step(config: dict[str, Any], out: Path, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    from .report import write_report

    return write_report(out, config["profile"])
