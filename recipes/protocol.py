"""Constants of the paper's test protocol, in a module that imports nothing heavy.

The command line builds its options (and `--help`) from these without importing
torch or the simulator; safenav_recipes.evaluation re-exports them.
"""

from __future__ import annotations

TEST_ROOMS = ("finalEnv", "envTest1", "envTest2", "envTest3", "envTest4", "envTest5")
"""The paper's test rooms: the last training room and the five unseen ones."""
