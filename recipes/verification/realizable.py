"""Violation rates over the states the robot can meet, not over the whole input box.

A realizable state is what the environment itself produces: a robot pose drawn uniformly
over the free space of a room (x, y uniform on the interior, heading uniform, kept when the
real collider touches nothing), a goal drawn by the spawn rule (a goal-grid cell whose tile
does not lie under the robot), and the observation the preset's lidar and encoding give at
that pose. The observation is `NavWorld`'s own (`NavWorld._observation` over the batched
caster read from a real SAPIEN scene of each room), so nothing of the encoding is repeated
here.

A property's precondition ("every beam of the left sector reads near") is tested with the
sectors of the property file, compiled for the preset: the same beams the box uses.

Sampling: one seeded stream of i.i.d. states (room uniform among the rooms given, then a
uniform pose on its interior, kept if free: uniform over the union of the rooms' free
spaces, which have the same size up to their obstacles). Each property keeps the first
`target` states of the stream that meet its precondition: those are i.i.d. draws from the
stream conditioned on the precondition, so an exact Clopper-Pearson interval holds for the
total; per room, the count is random but the room's states are i.i.d. given it.

Three judgements per state, all on the float32 network:
- `rate`: the property's own test on the logits (max forbidden >= max allowed), the same
  test as the box estimate and the certificates;
- `argmax_rate`: the greedy action is a forbidden one (at most `rate`; the two differ only
  when a free action such as backward wins);
- `forbidden_mass`: the mean softmax probability of the forbidden actions, i.e. the rate at
  which the sampling policy takes a forbidden action in these states.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
import torch

from safenav.preset import Preset
from safenav.robots import RobotSpec
from safenav.room import RoomSpec, get_room
from safenav.world import NavWorld

from .errors import VerificationInputError
from .estimate import clopper_pearson
from .network import Network
from .properties import Property, compile_property
from .spec import CompiledProperty

_GOAL_TRIES = 8  # a goal tile lies under the robot for well under 1 % of the draws

Progress = Callable[[int, int], None]
"""progress(done, total) of a long run."""


# -- preconditions ------------------------------------------------------------------


@dataclass(frozen=True)
class Precondition:
    """A property's input condition as a test on observations."""

    prop: Property
    """The property by meaning."""
    compiled: CompiledProperty
    """Its box and output lists for the preset."""
    near_beams: tuple[tuple[int, ...], ...]
    """Per near sector, its beams (the same `Sector.beams` the compiler uses)."""
    near_idx: tuple[int, ...]
    """Observation entries that must read below the threshold (the ranges of those beams)."""

    @classmethod
    def of(cls, prop: Property, preset: Preset) -> Precondition:
        sensor = preset.sensor
        beams = tuple(s.beams(sensor.beam_angles_deg) for s in prop.near)
        near = sorted({sensor.range_index(b) for sector in beams for b in sector})
        return cls(prop, compile_property(prop, preset), beams, tuple(near))

    def holds(self, obs: np.ndarray) -> np.ndarray:
        """(n,) mask: every near entry below the threshold (half-open, as the property reads it), all in the box."""
        lo = np.asarray(self.compiled.lower, np.float32)
        hi = np.asarray(self.compiled.upper, np.float32)
        inside = ((obs >= lo) & (obs <= hi)).all(1)
        return inside & (obs[:, list(self.near_idx)] < np.float32(self.prop.threshold)).all(1)

    @property
    def probe_beams(self) -> tuple[int, ...]:
        """One beam per near sector (its middle one): a cheap necessary test before the full one."""
        return tuple(sector[len(sector) // 2] for sector in self.near_beams)

    @property
    def all_beams(self) -> tuple[int, ...]:
        return tuple(sorted({b for sector in self.near_beams for b in sector}))


# -- drawing states -----------------------------------------------------------------


class _PoseBatch(NavWorld):
    """NavWorld's observation at arbitrary poses of its rooms, without moving any robot.

    Holds one row per state (pose, goal, room slot) and inherits `_observation`, so the
    lidar, the clipping and the goal encoding are the environment's own; only `scan` maps
    each row to the slot of its room in the world's caster.
    """

    def __init__(self, world: NavWorld, slot: np.ndarray, pose: np.ndarray, goal: np.ndarray):
        # Deliberately no NavWorld.__init__: the scene and the caster are `world`'s.
        self.preset, self.lidar, self.caster, self.beam_angles = world.preset, "fast", world.caster, world.beam_angles
        self.pose, self.goal, self._slot = pose, goal, slot

    def scan(self, slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        rows = np.arange(len(self.pose)) if slots is None else np.asarray(slots, np.int64)
        return self.caster.cast(self.pose[rows], self.beam_angles, self._slot[rows])


@dataclass
class States:
    """A batch of realizable states, in draw order."""

    room: np.ndarray
    """(n,) index into the sampler's rooms."""
    pose: np.ndarray
    """(n, 3) robot x, y, yaw (rad) in the room frame, rounded through float32 as PhysX holds it."""
    goal: np.ndarray
    """(n, 2) goal tile centre."""
    obs: np.ndarray
    """(n, obs_size) float32 observation."""
    index: np.ndarray
    """(n,) position of the state among the candidate poses of its draw."""

    _FIELDS = ("room", "pose", "goal", "obs", "index")

    def take(self, idx) -> States:
        return States(*(getattr(self, f)[idx] for f in self._FIELDS))

    @staticmethod
    def concat(parts: Sequence[States], obs_size: int) -> States:
        if not parts:
            return States(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 2)),
                          np.zeros((0, obs_size), np.float32), np.zeros(0, np.int64))
        return States(*(np.concatenate([getattr(p, f) for p in parts]) for f in States._FIELDS))


class StateSampler:
    """Draws realizable states in a fixed set of rooms for one preset, on its robot or on `robot`."""

    def __init__(self, rooms: Sequence[RoomSpec | str], preset: Preset, robot: str | RobotSpec | None = None):
        preset = preset if robot is None else preset.with_robot(robot)
        self.robot: RobotSpec = preset.robot
        self.rooms = [r if isinstance(r, RoomSpec) else get_room(r) for r in rooms]
        if not self.rooms:
            raise VerificationInputError("no room to draw states in")
        names = [r.name for r in self.rooms]
        if len(set(names)) != len(names):
            raise VerificationInputError(f"a room is listed twice: {names}")
        self.preset = preset
        # A real scene per room, the room in slot 0 as in the Gymnasium env: the caster reads its colliders
        # relative to the slot's origin, so another slot could round an obstacle's position differently.
        self.worlds = [NavWorld([r], preset, lidar="fast", shortest_paths=False) for r in self.rooms]
        self._short: dict[float, list] = {}

    @property
    def room_names(self) -> list[str]:
        return [r.name for r in self.rooms]

    def draw(self, n: int, rng: np.random.Generator, wanted: Sequence[Precondition] = ()
             ) -> tuple[States, np.ndarray]:
        """Draw `n` candidate poses (room, pose, heading); returns the free ones that may meet a `wanted`
        precondition (all free ones when `wanted` is empty) as states, and every candidate's room.

        With `wanted`, candidates are first screened on a few beams: a beam's distance does not depend on
        which other beams are cast, so a candidate whose probe beams are not all near cannot meet the
        precondition. The screen only saves work: the states returned are exactly the free candidates whose
        full observation meets some wanted precondition, plus some that do not (callers test `holds`).
        """
        room = rng.integers(len(self.rooms), size=n)
        # Every candidate's goal draws come from the stream too, so a state does not depend on the screen.
        u = rng.random((n, 3 + _GOAL_TRIES))
        half = np.array([r.interior for r in self.rooms]) / 2
        pose = np.empty((n, 3))
        pose[:, :2] = (2 * u[:, :2] - 1) * half[room]
        pose[:, 2] = (2 * u[:, 2] - 1) * math.pi
        pose = pose.astype(np.float32).astype(np.float64)  # what reset_slots would hold (float32 qpos)
        keep = np.arange(n)
        if wanted:
            for stage in ("probe_beams", "all_beams"):
                keep = keep[self._may_hold(pose[keep], room[keep], wanted, stage)]
        prints = self.robot.footprints(pose[keep])
        free = np.zeros(len(keep), bool)
        for k, r in enumerate(self.rooms):
            sel = np.flatnonzero(room[keep] == k)
            free[sel] = ~shapely.intersects(r._blocked_prepared, prints[sel])
        keep, prints = keep[free], prints[free]
        goal = self._goals(room[keep], prints, u[keep, 3:])
        obs = np.empty((len(keep), self.preset.sensor.obs_size), np.float32)
        for k, world in enumerate(self.worlds):
            sel = np.flatnonzero(room[keep] == k)
            if len(sel):
                batch = _PoseBatch(world, np.zeros(len(sel), np.int64), pose[keep[sel]], goal[sel])
                obs[sel] = batch._observation(np.arange(len(sel)))
        return States(room[keep].astype(np.int64), pose[keep], goal, obs, keep), room

    def _may_hold(self, pose: np.ndarray, room: np.ndarray, wanted: Sequence[Precondition], stage: str) -> np.ndarray:
        beams = sorted({b for pre in wanted for b in getattr(pre, stage)})
        reach = self.preset.sensor.max_range * max(pre.prop.threshold for pre in wanted)
        angles = self.worlds[0].beam_angles[beams]
        dist = np.empty((len(pose), len(beams)))
        for k, caster in enumerate(self._short_casters(reach)):
            sel = np.flatnonzero(room == k)
            if len(sel):
                dist[sel] = caster.cast(pose[sel], angles, np.zeros(len(sel), np.int64))[0]
        # A hair above the threshold: the float32 observation decides at the boundary, later. A hit
        # closer than half the footprint's smaller side lies inside the collider (the lidar sits at its
        # centre), so such a candidate is not free: this drops the poses inside obstacles before shapely
        # sees them.
        near = (dist < reach * (1 + 1e-6)) & (dist >= self.robot.inradius * (1 - 1e-6))
        col = {b: j for j, b in enumerate(beams)}
        ok = np.zeros(len(pose), bool)
        for pre in wanted:
            ok |= near[:, [col[b] for b in getattr(pre, stage)]].all(1)
        return ok

    def _short_casters(self, reach: float) -> list:
        """The rooms' casters with beams cut at `reach` (a little beyond): the same distances below it,
        found sooner, since obstacles past the cut are skipped."""
        if reach not in self._short:
            self._short[reach] = []
            for world in self.worlds:
                short = copy.copy(world.caster)
                short.max_range = reach * (1 + 1e-3)
                self._short[reach].append(short)
        return self._short[reach]

    def _goals(self, room: np.ndarray, prints: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The spawn rule's goal: a uniform goal-grid cell, redrawn while its tile touches the robot
        (try t uses the uniforms u[:, t]; after the last try the last cell stays, as in `draw_spawn`)."""
        goal = np.zeros((len(room), 2))
        for k, r in enumerate(self.rooms):
            sel = np.flatnonzero(room == k)
            cells, (gx, gy) = r.goal_cells, (r.goal_size[0] / 2, r.goal_size[1] / 2)
            for t in range(u.shape[1]):
                if not len(sel):
                    break
                g = cells[np.minimum((u[sel, t] * len(cells)).astype(np.int64), len(cells) - 1)]
                goal[sel] = g
                tiles = shapely.box(g[:, 0] - gx, g[:, 1] - gy, g[:, 0] + gx, g[:, 1] + gy)
                sel = sel[shapely.intersects(prints[sel], tiles)]
        return goal


# -- sampling per property ----------------------------------------------------------


@dataclass(frozen=True)
class SampleConfig:
    """How many realizable states to draw."""

    target: int = 10_000
    """Qualifying states per property (the first ones of the stream)."""
    max_candidates: int = 20_000_000
    """Stop after this many candidate poses even if a property has fewer qualifying states."""
    batch: int = 65_536
    """Candidate poses drawn per step."""
    seed: int = 0
    """Seed of the state stream: same seed, same states."""


@dataclass
class PropertyStates:
    """The qualifying states of one property and how many candidate poses the stream needed for them."""

    pre: Precondition
    states: States
    candidates: int = 0
    """Candidate poses of the stream up to the last state kept (free or not)."""
    candidates_by_room: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """The same, per room."""


@dataclass
class StateSet:
    """What `sample_states` drew."""

    rooms: list[str]
    per_property: list[PropertyStates]
    candidates: int
    """Candidate poses drawn in all."""
    seconds: float


def sample_states(sampler: StateSampler, preconditions: Sequence[Precondition], config: SampleConfig = SampleConfig(),
                  progress: Progress | None = None) -> StateSet:
    """Draw the stream until every property has `config.target` qualifying states (or `max_candidates`)."""
    if config.target < 1 or config.batch < 1 or config.max_candidates < 1:
        raise VerificationInputError("target, batch and max_candidates must be at least 1")
    t0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    n_rooms, obs_size = len(sampler.rooms), sampler.preset.sensor.obs_size
    parts: list[list[States]] = [[] for _ in preconditions]
    have = [0] * len(preconditions)
    seen = [0] * len(preconditions)
    seen_room = [np.zeros(n_rooms, np.int64) for _ in preconditions]
    done = [False] * len(preconditions)
    candidates = 0
    while not all(done) and candidates < config.max_candidates:
        n = min(config.batch, config.max_candidates - candidates)
        wanted = [pre for pre, d in zip(preconditions, done, strict=True) if not d]
        states, rooms = sampler.draw(n, rng, wanted)
        candidates += n
        for i, pre in enumerate(preconditions):
            if done[i]:
                continue
            q = np.flatnonzero(pre.holds(states.obs))
            need = config.target - have[i]
            if len(q) >= need:
                q, done[i] = q[:need], True
                upto = int(states.index[q[-1]]) + 1
            else:
                upto = n
            parts[i].append(states.take(q))
            have[i] += len(q)
            seen[i] += upto
            seen_room[i] += np.bincount(rooms[:upto], minlength=n_rooms)
        if progress is not None:
            progress(sum(have), config.target * len(preconditions))
    per = [PropertyStates(pre, States.concat(parts[i], obs_size), seen[i], seen_room[i])
           for i, pre in enumerate(preconditions)]
    return StateSet(sampler.room_names, per, candidates, time.perf_counter() - t0)


# -- judging the policy -------------------------------------------------------------


@dataclass(frozen=True)
class Judged:
    """Per state: property violated on the logits, greedy action forbidden, probability of forbidden actions."""

    violated: np.ndarray
    argmax_forbidden: np.ndarray
    forbidden_mass: np.ndarray


def judge(net: Network, prop: CompiledProperty, obs: np.ndarray) -> Judged:
    """The three judgements of the module docstring for the states `obs`."""
    with torch.inference_mode():
        y = net(torch.as_tensor(obs, dtype=torch.float32)).double().numpy() if len(obs) else \
            np.zeros((0, net.n_out))
    f, a = list(prop.forbidden_idx), list(prop.allowed_idx)
    violated = y[:, f].max(1) >= y[:, a].max(1) if len(y) else np.zeros(0, bool)
    argmax_forbidden = np.isin(y.argmax(1), f) if len(y) else np.zeros(0, bool)
    z = np.exp(y - y.max(1, keepdims=True)) if len(y) else y
    mass = z[:, f].sum(1) / z.sum(1) if len(y) else np.zeros(0)
    return Judged(violated, argmax_forbidden, mass)


def rate_summary(j: Judged, confidence: float, candidates: int | None = None) -> dict:
    """Counts, rates and exact intervals of the three judgements (NaN rates on no state)."""
    n = len(j.violated)
    out: dict = {"states": n}
    for key, mask in (("", j.violated), ("argmax_", j.argmax_forbidden)):
        k = int(mask.sum())
        low, high = clopper_pearson(k, n, confidence) if n else (math.nan, math.nan)
        out.update({f"{key}violations": k, f"{key}rate": k / n if n else math.nan, f"{key}low": low,
                    f"{key}high": high})
    out["forbidden_mass"] = float(j.forbidden_mass.mean()) if n else math.nan
    if candidates is not None:
        out["candidates"] = int(candidates)
        out["share"] = n / candidates if candidates else math.nan
    return out


def realizable_rates(net: Network, state_set: StateSet, confidence: float = 0.99) -> list[dict]:
    """Per property: the total and per-room summaries (see `rate_summary`) of the sampled states."""
    out = []
    for ps in state_set.per_property:
        t0 = time.perf_counter()
        j = judge(net, ps.pre.compiled, ps.states.obs)
        rooms = {}
        for k, name in enumerate(state_set.rooms):
            sel = ps.states.room == k
            rooms[name] = rate_summary(Judged(j.violated[sel], j.argmax_forbidden[sel], j.forbidden_mass[sel]),
                                       confidence, int(ps.candidates_by_room[k]))
        total = rate_summary(j, confidence, ps.candidates)
        out.append({"total": total, "rooms": rooms, "confidence": confidence,
                    "judge_seconds": time.perf_counter() - t0})
    return out
