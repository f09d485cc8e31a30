"""Small real step functions for the pipeline tests: they write files and count their runs."""

import json
from pathlib import Path


def _count(out: Path, name: str) -> None:
    log = out / "calls.log"
    with open(log, "a") as f:
        f.write(name + "\n")


def make_number(config, out: Path):
    _count(out, f"number:{config['value']}")
    (out / f"number-{config['value']}.txt").write_text(str(config["value"]))
    return {"value": config["value"]}


def make_number_together(config, out: Path):
    """make_number, once the steps of every value in config["together"] have started: such steps can
    only finish if they run at the same time, in different processes. Adds this process's pid."""
    import os
    import time

    (out / f"started-{config['value']}.pid").write_text(str(os.getpid()))
    deadline = time.monotonic() + 60
    while not all((out / f"started-{v}.pid").exists() for v in config["together"]):
        if time.monotonic() > deadline:
            raise TimeoutError("the other steps never ran alongside this one")
        time.sleep(0.02)
    return {**make_number(config, out), "pid": os.getpid()}


def add_numbers(config, out: Path):
    _count(out, "sum")
    total = sum(int((out / f"number-{v}.txt").read_text()) for v in config["values"])
    (out / "sum.json").write_text(json.dumps(total))
    return {"sum": total}


def fail(config, out: Path):
    _count(out, "fail")
    raise RuntimeError("this step fails on purpose")


def wait_for_release(config, out: Path):
    """Say it started (its pid), wait until the test creates `release`, then write its output."""
    import os
    import time

    (out / f"started-{config['name']}.pid").write_text(str(os.getpid()))
    while not (out / "release").exists():
        time.sleep(0.02)
    (out / f"finished-{config['name']}.txt").write_text("written after the release\n")
    return {"name": config["name"]}


def report_process(config, out: Path):
    """This process's pid, and a value read from a module file the test may edit between steps."""
    import importlib
    import os
    import sys

    sys.path.insert(0, str(out))
    edited = importlib.import_module("edited_module")
    return {"pid": os.getpid(), "value": edited.VALUE}


def edit_module(config, out: Path):
    """Change the module that report_process reads: a code edit in the middle of a run."""
    (out / "edited_module.py").write_text(f"VALUE = {config['value']}\n")
    return {}
