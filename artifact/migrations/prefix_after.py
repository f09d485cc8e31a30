"""One-off: the records of runs that started from a shared prefix, re-keyed for `Step.after`.

A run started from another run's shared prefix used to hold that run's train step among its `deps`, so its
key held the other run's key and retraining the other run's later stages reran it. Its result depends only on
its own configuration (the prefix stages are checked against it), so that step is now an `after`: ordered,
not keyed. This rewrites such records of a results folder (their key, `deps` and `after`), each after checking
that its configuration and input hashes are the step's; nothing is recomputed. Run once on results/authors:

    python -m safenav_artifact.migrations.prefix_after results/authors
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from safenav_recipes.atomic import write_json

from ..pipeline import Pipeline
from ..profiles import get_profile
from ..steps import build_steps


def main(folder: str) -> int:
    out = Path(folder)
    manifest = json.loads((out / "manifest.json").read_text())
    profile = get_profile(manifest["profile"]["name"])
    pipe = Pipeline(build_steps(profile), out)
    changed = 0
    for sid, step in pipe.steps.items():
        path = pipe.record_path(sid)
        if not step.after or not path.exists():
            continue
        rec = json.loads(path.read_text())
        if rec.get("key") == pipe.keys[sid]:
            continue
        if rec["config"] != step.config or rec["inputs"] != pipe.digests[sid] or rec["deps"] != list(step.after):
            raise SystemExit(f"{path}: its configuration, inputs or dependencies are not the step's; not re-keyed")
        write_json(path, {**rec, "key": pipe.keys[sid], "deps": [], "after": list(step.after)})
        changed += 1
        print(f"re-keyed {sid}")
    print(f"{changed} record(s) re-keyed")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
