"""`InputError`, the base class of the errors that mean bad input, without importing Gymnasium.

The class lives in safenav.errors (the lowest layer, so that the rooms, the recipes and
the command line share it). Importing a submodule the usual way first runs
safenav/__init__, which imports Gymnasium to register the environments: 0.4 s that
`artifact --help` must not pay. So, when the package is not imported yet, this module
loads that one dependency-free file under its own name; a later `import safenav` finds it
in sys.modules, and every layer sees one and the same class.
"""

from __future__ import annotations

import importlib.util
import sys

_NAME = "safenav.errors"


def _errors_module():
    if _NAME in sys.modules or "safenav" in sys.modules:
        return importlib.import_module(_NAME)
    package = importlib.util.find_spec("safenav")
    spec = importlib.util.spec_from_file_location(_NAME, f"{package.submodule_search_locations[0]}/errors.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[_NAME] = module
    spec.loader.exec_module(module)
    return module


InputError = _errors_module().InputError

__all__ = ["InputError"]
