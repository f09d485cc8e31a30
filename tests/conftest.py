"""The test process pins its float kernels first, as every `artifact` process does, so that what a
test computes in-process has the bits its subprocesses compute."""

import safenav_artifact  # noqa: F401  (import side effect: safenav_artifact.numerics.pin_numerics)
