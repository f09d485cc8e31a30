"""Profiles of `artifact reproduce-all`: how much of the paper's protocol to run."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Profile:
    """One scale of the whole pipeline."""

    name: str
    """Profile id; results go to results/<name>/."""
    train_profile: str
    """Budget scale passed to training: "paper" (6M steps a run) or "quick"."""
    methods: tuple[str, ...]
    """Training methods compared (curricula under recipes/curricula/)."""
    train_seeds: tuple[int, ...]
    """Training seeds per method (paper: 3 randomly seeded runs)."""
    eval_rooms: tuple[str, ...]
    """Rooms of the testing experiment (paper: finalEnv and the five unseen rooms)."""
    eval_seeds: tuple[int, ...]
    """Evaluation seeds (paper: three seeded runs)."""
    eval_episodes: int
    """Episodes per (policy, room, seed) (paper: 1000)."""
    eval_model: str
    """Which checkpoint of a run is tested: "best" = highest rolling success in the last stage, or a file stem."""
    verify_models: int
    """Best checkpoints per run that are verified (paper Table 2: the 5 best models)."""
    verify_half_width: float
    """Half-width of the violation-rate estimate's confidence interval."""
    verify_confidence: float
    """Confidence level of that interval."""
    bracket_boxes: int
    """Sub-boxes bounded per property for the certified bracket (a box budget keeps results bit-identical)."""
    realizable_states: int = 10_000
    """States the robot can meet in the test rooms, per property, over which the violation rate is measured."""
    certify_states: int = 1_000
    """Of those, per property, the states whose certified radius is computed."""

    def as_dict(self) -> dict:
        return asdict(self)


_TEST_ROOMS = ("finalEnv", "envTest1", "envTest2", "envTest3", "envTest4", "envTest5")

PAPER = Profile(
    name="paper", train_profile="paper", methods=("e2e", "tol", "ft"), train_seeds=(0, 1, 2),
    eval_rooms=_TEST_ROOMS, eval_seeds=(0, 1, 2), eval_episodes=1000, eval_model="best",
    verify_models=5, verify_half_width=0.001, verify_confidence=0.99, bracket_boxes=8192,
)

QUICK = Profile(
    name="quick", train_profile="quick", methods=("e2e", "tol", "ft"), train_seeds=(0, 1, 2),
    eval_rooms=_TEST_ROOMS, eval_seeds=(0, 1, 2), eval_episodes=40, eval_model="best",
    verify_models=5, verify_half_width=0.005, verify_confidence=0.99, bracket_boxes=2048,
    realizable_states=2_000, certify_states=200,
)

PROFILES = {p.name: p for p in (PAPER, QUICK)}


def get_profile(name: str) -> Profile:
    """The profile called `name`; a clear error names the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; known profiles: {sorted(PROFILES)}") from None
