"""Profiles of `artifact reproduce-all`: how much of the paper's protocol to run."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from safenav_recipes.errors import InputError
from safenav_recipes.protocol import TEST_ROOMS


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
    preset: str = "paper"
    """Agent preset of the trained runs (safenav.preset): the world, the reward and the network size."""
    realizable_states: int = 10_000
    """States the robot can meet in the test rooms, per property, over which the violation rate is measured."""
    certify_states: int = 1_000
    """Of those, per property, the states whose certified radius is computed."""
    reference_policies: bool = False
    """Also evaluate and verify the authors' released networks (authors:e2e, :tol, :ft; released preset only)."""
    learner: str = "artifact"
    """Named learner of the trainings (safenav_recipes.learners): "artifact" or "authors"."""
    curricula: tuple[tuple[str, str], ...] = ()
    """(method, curriculum) pairs where a method trains another curriculum than its own, e.g. ("tol", "tol-authors")."""
    description: str = field(default="", compare=False)
    """One line on what the profile runs, for `artifact reproduce-all --help`; not part of the results' records."""

    def curriculum(self, method: str) -> str:
        """The curriculum a method trains in this profile (its own unless `curricula` says otherwise)."""
        return dict(self.curricula).get(method, method)

    def as_dict(self) -> dict:
        d = asdict(self)
        del d["description"]  # words, not a setting: the records of every run keep their keys
        if d["preset"] == "paper":
            # Left out for the default, so the records of runs made before presets were a profile field
            # (results/paper, results/quick) keep their keys.
            del d["preset"]
        for key, default in (("reference_policies", False), ("learner", "artifact"), ("curricula", ())):
            if d[key] == default:
                del d[key]  # likewise
        return d


PAPER = Profile(
    name="paper", train_profile="paper", methods=("e2e", "tol", "ft"), train_seeds=(0, 1, 2),
    eval_rooms=TEST_ROOMS, eval_seeds=(0, 1, 2), eval_episodes=1000, eval_model="best",
    verify_models=5, verify_half_width=0.001, verify_confidence=0.99, bracket_boxes=8192,
    description="the paper's budgets and protocol, 3 methods x 3 seeds, 1000 episodes per room and seed",
)

QUICK = Profile(
    name="quick", train_profile="quick", methods=("e2e", "tol", "ft"), train_seeds=(0, 1, 2),
    eval_rooms=TEST_ROOMS, eval_seeds=(0, 1, 2), eval_episodes=40, eval_model="best",
    verify_models=5, verify_half_width=0.005, verify_confidence=0.99, bracket_boxes=2048,
    realizable_states=2_000, certify_states=200,
    description="a pipeline check in minutes, 1/100 of the budgets and 40 episodes per room and seed",
)

# The paper's protocol in the other worlds: the same budgets (1M / 2M / 3M, E2E 6M), seeds, rooms and
# verification; only the preset differs. Results go to results/<name>/.
PAPER_NORMALISED = replace(
    PAPER, name="paper-normalised", preset="paper-normalised",
    description="the paper's, progress in normalised distance: 10 x the change of distance / 67.9 m",
)
RELEASED = replace(
    PAPER, name="released", preset="released", reference_policies=True,
    description="the paper's in the authors' build: 17 x 3 rays, its actions, a 2 x 64 network, "
                "-30 / +100 / 0.4 per metre, 1500 steps; the authors' networks beside",
)
AUTHORS = replace(
    PAPER, name="authors", preset="released", learner="authors", train_seeds=(0,), curricula=(("tol", "tol-authors"),),
    # One seed: the authors' learner costs about six times the artifact learner's time per step.
    description="the authors' learner in the build's world, ToL as their code ran it, one seed per method",
)

PROFILES = {p.name: p for p in (PAPER, QUICK, PAPER_NORMALISED, RELEASED, AUTHORS)}


def get_profile(name: str) -> Profile:
    """The profile called `name`; a clear error names the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise InputError(f"unknown profile {name!r}; known profiles: {sorted(PROFILES)}") from None
