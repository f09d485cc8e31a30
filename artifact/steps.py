"""The steps of `artifact reproduce-all`: train, evaluate, verify, report.

Each function takes its step's configuration (JSON) and the output folder, does
its work through the recipes' own APIs (the same code the recipe scripts run),
writes its files under the output folder and returns a small dict of outputs
that the pipeline stores in the step's record.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from .pipeline import Step
from .profiles import Profile
from .tracking import log_step_summary, pipeline_group


def run_name(method: str, seed: int) -> str:
    """The folder name of one training run, e.g. "tol-s0"."""
    return f"{method}-s{seed}"


REFERENCE_METHODS = ("e2e", "tol", "ft")
"""The authors' released networks, one per method: run names "authors-<method>", models "authors:<method>"."""


def parse_run_name(name: str) -> tuple[str, int]:
    """The inverse of `run_name`; a reference network ("authors-tol") has seed 0."""
    if name.startswith("authors-"):
        return name, 0
    method, seed = name.rsplit("-s", 1)
    return method, int(seed)


def build_steps(profile: Profile) -> list[Step]:
    """The pipeline of one profile: 3 methods x 3 seeds trained, each evaluated and verified, then the report."""
    steps: list[Step] = []
    for method in profile.methods:
        for seed in profile.train_seeds:
            name = run_name(method, seed)
            train = {"method": method, "seed": seed, "profile": profile.train_profile}
            if profile.preset != "paper":  # the default stays out, so paper-preset step keys are unchanged
                train["preset"] = profile.preset
            if profile.learner != "artifact":  # likewise
                train["learner"] = profile.learner
            if profile.curriculum(method) != method:
                train["curriculum"] = profile.curriculum(method)
            steps.append(Step(f"train/{name}", "safenav_artifact.steps:train_step", train, kind="remote"))
            steps.append(Step(f"evaluate/{name}", "safenav_artifact.steps:evaluate_step", {
                "run": name, "model": profile.eval_model, "rooms": list(profile.eval_rooms),
                "eval_seeds": list(profile.eval_seeds), "episodes": profile.eval_episodes,
            }, deps=(f"train/{name}",), kind="remote"))
            steps.append(Step(f"verify/{name}", "safenav_artifact.steps:verify_step", {
                "run": name, "models": profile.verify_models, "half_width": profile.verify_half_width,
                "confidence": profile.verify_confidence, "bracket_boxes": profile.bracket_boxes,
                "estimate_seed": 0,
            }, deps=(f"train/{name}",), kind="remote"))
            steps.append(_states_step(profile, name, {"models": profile.verify_models}, (f"train/{name}",)))
    if profile.reference_policies:
        for method in REFERENCE_METHODS:
            name = f"authors-{method}"
            steps.append(Step(f"evaluate/{name}", "safenav_artifact.steps:evaluate_step", {
                "run": name, "model": f"authors:{method}", "rooms": list(profile.eval_rooms),
                "eval_seeds": list(profile.eval_seeds), "episodes": profile.eval_episodes}, kind="remote"))
            steps.append(Step(f"verify/{name}", "safenav_artifact.steps:verify_step", {
                "run": name, "model": f"authors:{method}", "models": 1, "half_width": profile.verify_half_width,
                "confidence": profile.verify_confidence, "bracket_boxes": profile.bracket_boxes,
                "estimate_seed": 0}, kind="remote"))
            steps.append(_states_step(profile, name, {"model": f"authors:{method}", "models": 1}, ()))
            steps.append(_readings_step(profile, name, f"authors:{method}"))
    every = tuple(s.id for s in steps)
    steps.append(Step("report", "safenav_artifact.steps:report_step", {"profile": profile.as_dict()}, deps=every))
    return steps


def _states_step(profile: Profile, run: str, which: dict[str, Any], deps: tuple[str, ...]) -> Step:
    """Violation rates over realizable states and local certificates: a step of its own, so that the box
    verification's records (and their keys) stay as they were."""
    return Step(f"states/{run}", "safenav_artifact.steps:states_step", {
        "run": run, **which, "confidence": profile.verify_confidence, "rooms": list(profile.eval_rooms),
        "realizable_states": profile.realizable_states, "certify_states": profile.certify_states,
        "realizable_seed": 0}, deps=deps, kind="remote")


def _readings_step(profile: Profile, run: str, model: str) -> Step:
    """The paper's Theta0 as printed (its indices on the network's own layout) and every property with the
    hit flags at their 0/1 values: a step of its own, beside the box verification, whose record it leaves as it was."""
    from safenav_recipes.verification.index_form import load_index_properties

    return Step(f"readings/{run}", "safenav_artifact.steps:readings_step", {
        "run": run, "model": model, "literal": [p.as_dict() for p in load_index_properties()],
        "half_width": profile.verify_half_width, "confidence": profile.verify_confidence,
        "estimate_seed": 0}, kind="remote")


# -- train ----------------------------------------------------------------------


def train_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
    from safenav.preset import get_preset
    from safenav_recipes.curriculum import load_curriculum
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.run_dir import RunDir, config_hash
    from safenav_recipes.train import TrainConfig, train

    run = RunDir(out / "runs" / run_name(config["method"], config["seed"]))
    # `out` relative to the results folder: the run's config and checkpoints hold no path of this machine.
    cfg = replace(TrainConfig(), **learner_overrides(config.get("learner", "artifact")),
                  method=config.get("curriculum", config["method"]), seed=config["seed"], profile=config["profile"],
                  preset=config.get("preset", "paper"), out=str(run.path.relative_to(out)))
    curriculum = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                                 n_hidden=len(get_preset(cfg.preset).hidden_layers))
    wanted = config_hash(cfg, curriculum)
    run.discard_if_stale(wanted)  # a run of an older configuration: this pipeline's own cache, stale
    summary = train(cfg, resume=True, quiet=True, root=out, group=pipeline_group(out, config["method"]))
    return {"run_dir": str(run.path.relative_to(out)), "config_hash": wanted, "steps": summary.get("steps"),
            "final": summary.get("final"), "wall_s": summary.get("wall_s")}


def _best_checkpoints(out: Path, run: str, k: int) -> list[Path]:
    """The k best checkpoints of a run's last stage, best first."""
    from safenav_recipes.run_dir import RunDir

    return RunDir(out / "runs" / run).best(k)


def _model_paths(out: Path, config: dict[str, Any], k: int) -> list[Path | str]:
    """What a step tests: a run's k best checkpoints, a named checkpoint, or a reference network's name."""
    from safenav_recipes.run_dir import RunDir

    model = config.get("model", "best")
    if model.startswith("authors:"):
        return [model]
    if model == "best":
        return _best_checkpoints(out, config["run"], k)
    return [RunDir(out / "runs" / config["run"]).checkpoint(model)]


# -- evaluate -------------------------------------------------------------------


def evaluate_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
    from safenav_recipes.evaluation import EvalConfig, evaluate, relabel, write_results

    ckpt = _model_paths(out, config, 1)[0]
    cfg = EvalConfig(rooms=tuple(config["rooms"]), seeds=tuple(config["eval_seeds"]),
                     episodes=config["episodes"], workers=1)
    # Checkpoints named relative to the results folder: the files hold no path of this machine.
    names = {str(ckpt): str(ckpt.relative_to(out))} if isinstance(ckpt, Path) else {}  # "authors:tol" stays
    result = relabel(evaluate([str(ckpt)], cfg), names)
    written = write_results(result, out / "eval" / config["run"])
    method, seed = parse_run_name(config["run"])
    metrics = {f"{row['room']}/{k}": row[k] for row in result.summary
               for k in ("success_rate", "collision_rate", "timeout_rate", "deviation_mean")}
    log_step_summary(out, "evaluate", method, seed, config, metrics, group=pipeline_group(out, method))
    return {"files": {k: str(Path(v).relative_to(out)) for k, v in written.items()}}


# -- verify ---------------------------------------------------------------------


def verify_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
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
        props = compile_properties(get_preset(meta["preset"]))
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
    target = out / "verify" / f"{config['run']}.json"
    write_json(target, {"run": config["run"], "confidence": config["confidence"], "rows": rows})
    return {"file": str(target.relative_to(out))}


def readings_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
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
    meaning = list(compile_properties(preset))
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
    target = out / "verify" / f"{config['run']}-readings.json"
    write_json(target, {"run": config["run"], "model": config["model"], "preset": preset.name,
                        "confidence": config["confidence"], "literal": compiled, "rows": rows})
    return {"file": str(target.relative_to(out))}


def states_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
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

        props = compile_properties(get_preset(meta["preset"]))
        for prop, row in zip(props, _realizable_rows(net, meta["preset"], config, state_sets), strict=True):
            rows.append({"model": Path(path).name, "property": prop.name, **row})
    method, seed = parse_run_name(config["run"])
    metrics = {f"{p}/realizable_violation_rate": float(sum(r["realizable"]["rate"] or 0.0 for r in rows
                                                          if r["property"] == p))
               / max(1, sum(r["property"] == p for r in rows)) for p in {r["property"] for r in rows}}
    log_step_summary(out, "states", method, seed, config, metrics, group=pipeline_group(out, method))
    target = out / "verify" / f"{config['run']}-states.json"
    write_json(target, {"run": config["run"], "confidence": config["confidence"], "rows": rows})
    return {"file": str(target.relative_to(out))}


def _realizable_rows(net, preset_name: str, config: dict[str, Any], state_sets: dict[str, Any]) -> list[dict]:
    """Per property (file order): the rate over realizable states and the certified fractions."""
    from safenav.preset import get_preset
    from safenav_recipes.verification import certify as C
    from safenav_recipes.verification import load_properties
    from safenav_recipes.verification import realizable as R

    if preset_name not in state_sets:
        preset = get_preset(preset_name)
        pres = [R.Precondition.of(p, preset) for p in load_properties()]
        state_sets[preset_name] = R.sample_states(R.StateSampler(config["rooms"], preset), pres, R.SampleConfig(
            target=config["realizable_states"], seed=config["realizable_seed"]))
    state_set = state_sets[preset_name]
    out = []
    for ps, rate in zip(state_set.per_property, R.realizable_rates(net, state_set, config["confidence"]), strict=True):
        cert = C.certify(net, ps.pre.compiled, ps.states.obs[: config["certify_states"]])
        summary = C.certificate_summary(cert, config["confidence"])
        tot = rate["total"]
        out.append({
            "realizable": {k: tot[k] for k in ("states", "candidates", "violations", "rate", "low", "high",
                                               "argmax_rate", "forbidden_mass")},
            "realizable_rooms": {room: {k: r[k] for k in ("states", "violations", "rate")}
                                 for room, r in rate["rooms"].items()},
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


def report_step(config: dict[str, Any], out: Path) -> dict[str, Any]:
    from .report import write_report

    return write_report(out, config["profile"])
