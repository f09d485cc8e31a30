"""The path-deviation metric's shortest paths: exact for a disc of the robot's half-width among the
obstacles grown by it (rounded corners), finite for every start the collider accepts."""

import math

import networkx as nx
import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box
from shapely.ops import unary_union

from safenav.preset import DEFAULT_ROBOT
from safenav.robots import load_robot
from safenav.room import get_room, parse_room, room_names
from safenav.shortest_path import ShortestPaths
from safenav.spawn import draw_spawn, spawn_rule
from safenav_recipes.evaluation.seeding import episode_spawn

R = load_robot(DEFAULT_ROBOT).clearance  # the RB-Kairos's half-width

# Evaluation episodes (room, seed, episode) whose start the earlier mitred growth put inside an obstacle.
MITRE_INFINITE = [("envTest1", 1, 182), ("envTest1", 1, 834), ("envTest2", 0, 527), ("envTest2", 0, 905),
                  ("finalEnv", 1, 430), ("finalEnv", 1, 690), ("finalEnv", 1, 730)]


def _one_box_room(size=(2.0, 2.0), interior=20.0):
    data = {"name": "one-box", "role": "test", "walls": {"interior": [interior, interior], "thickness": 1.0,
                                                         "height": 2.0},
            "spawn": {"grid": [-8, 8]}, "goal": {"size": [1.0, 1.0]},
            "box": [{"name": "b", "center": [0.0, 0.0], "size": list(size), "yaw_deg": 0.0, "height": 1.0}]}
    return parse_room(data, "one-box.toml")


def _tangent(p, c, r, upper: bool):
    """Length of the tangent from p to circle (c, r) and the angle of its touch point (the upper one)."""
    d = math.dist(p, c)
    base = math.atan2(p[1] - c[1], p[0] - c[0])
    half = math.acos(r / d)
    angles = [(base + half) % (2 * math.pi), (base - half) % (2 * math.pi)]
    angle = max(angles, key=lambda a: math.sin(a)) if upper else min(angles, key=lambda a: math.sin(a))
    return math.sqrt(d * d - r * r), angle


def test_path_round_a_box_is_tangents_arcs_and_the_offset_edge():
    """Round a 2 x 2 m box from (-3, 0) to (3, 0): tangent, arc about the corner, the edge offset by the
    disc's radius, arc, tangent; the mitred growth would add its corners' detour."""
    sp = ShortestPaths(_one_box_room())
    t, angle = _tangent((-3.0, 0.0), (-1.0, 1.0), R, upper=True)
    assert math.pi / 2 < angle < math.pi  # the touch point lies on the corner circle's upper-left quarter
    want = 2 * (t + R * (angle - math.pi / 2)) + 2.0
    assert sp.length((-3.0, 0.0), (3.0, 0.0)) == pytest.approx(want, abs=1e-9)
    # Straight where the segment stays clear; from a side of the box to the opposite one by symmetry.
    assert sp.length((-3.0, 5.0), (3.0, 5.0)) == pytest.approx(6.0, abs=1e-12)
    assert sp.length((0.0, -3.0), (0.0, 3.0)) == pytest.approx(want, abs=1e-9)
    # A point inside the grown box has no path.
    assert sp.length((-1.0 - 0.9 * R, 0.0), (3.0, 5.0)) == math.inf


def test_gap_narrower_than_the_disc_is_closed_and_wider_is_open():
    """Two boxes a gap apart: the disc passes a gap of its diameter plus a hair, not one a hair under it."""
    def room(gap):
        half = 1.0 + gap / 2
        data = {"name": "gap", "role": "test", "walls": {"interior": [20.0, 20.0], "thickness": 1.0, "height": 2.0},
                "spawn": {"grid": [-8, 8]}, "goal": {"size": [1.0, 1.0]},
                "box": [{"name": n, "center": [x, 0.0], "size": [2.0, 14.0], "yaw_deg": 0.0, "height": 1.0}
                        for n, x in (("a", -half), ("b", half))]}
        return ShortestPaths(parse_room(data, "gap.toml"))

    assert room(2 * R + 1e-6).length((0.0, -8.0), (0.0, 8.0)) == pytest.approx(16.0, abs=1e-9)
    detour = room(2 * R - 1e-6).length((0.0, -8.0), (0.0, 8.0))
    assert math.isfinite(detour) and detour > 19.0  # round a box end: about 2 x 2.9 + 14 m


def _round_reference(room, quad_segs=16):
    """The free space as shapely polygons with round joins (chords inside the true arcs, so the free space
    is a little larger) and a visibility graph over its corners: a lower bound that is tight to ~1e-5."""
    hx, hy = room.interior[0] / 2, room.interior[1] / 2
    grown = unary_union([b.footprint().buffer(R, quad_segs=quad_segs) for b in room.boxes]
                        + [Point(s.center[:2]).buffer(s.radius + R, quad_segs=4 * quad_segs) for s in room.spheres])
    exact = box(-hx + R, -hy + R, hx - R, hy - R).difference(grown)
    corners = np.unique(np.round(np.concatenate([np.asarray(ring.coords[:-1]) for part in getattr(
        exact, "geoms", [exact]) for ring in [part.exterior, *part.interiors]]), 9), axis=0)
    free = exact.buffer(1e-7)  # segments along the free region's own edges count as inside
    shapely.prepare(free)
    i, j = np.triu_indices(len(corners), 1)
    seen = shapely.contains(free, shapely.linestrings(np.stack([corners[i], corners[j]], axis=1)))
    graph = nx.Graph()
    graph.add_weighted_edges_from((int(a), int(b), float(np.hypot(*(corners[a] - corners[b]))))
                                  for a, b in zip(i[seen], j[seen], strict=True))

    def length(s, g):
        if free.contains(shapely.LineString([s, g])):
            return float(np.hypot(*(np.subtract(g, s))))
        for name, p in (("s", s), ("g", g)):
            vis = shapely.contains(free, shapely.linestrings(
                np.stack([np.broadcast_to(p, corners.shape), corners], axis=1)))
            graph.add_weighted_edges_from((name, int(k), float(np.hypot(*(corners[k] - p))))
                                          for k in np.flatnonzero(vis))
        try:
            return nx.dijkstra_path_length(graph, "s", "g")
        except nx.NetworkXNoPath:
            return math.inf
        finally:
            graph.remove_nodes_from(["s", "g"])

    return length


@pytest.mark.parametrize("room_name", ["finalEnv", "envTest2", "envTest4"])
def test_lengths_match_a_fine_polygon_reference(room_name):
    """Against round joins drawn with 64 chords a circle: never shorter than that lower bound, and above it by
    less than the chords cut off (relative 1e-4)."""
    room = get_room(room_name)
    sp, ref = ShortestPaths(room), _round_reference(room)
    for e in range(40):
        spawn = episode_spawn(room, 3, e)
        exact, low = sp.length(spawn.robot[:2], spawn.goal), ref(np.array(spawn.robot[:2]), np.array(spawn.goal))
        assert low <= exact + 1e-9
        assert exact <= low * (1 + 1e-4)


@pytest.mark.parametrize("room_name", room_names())
def test_every_start_the_collider_accepts_has_a_finite_path(room_name):
    """Spawns drawn as episodes draw them (real collider, goal tile rule) all get a finite shortest path, no
    shorter than the straight line."""
    room = get_room(room_name)
    sp = ShortestPaths(room)
    rng = np.random.default_rng(1234)
    lengths, straight = [], []
    for _ in range(1000):
        spawn = draw_spawn(room, rng)
        lengths.append(sp.length(spawn.robot[:2], spawn.goal))
        straight.append(math.dist(spawn.robot[:2], spawn.goal))
    lengths = np.array(lengths)
    assert np.isfinite(lengths).all(), f"{(~np.isfinite(lengths)).sum()} spawns without a path in {room_name}"
    assert (lengths >= np.array(straight) - 1e-9).all()


@pytest.mark.parametrize(("room_name", "seed", "episode"), MITRE_INFINITE)
def test_evaluation_episodes_that_mitred_corners_shut_in_have_a_path(room_name, seed, episode):
    room = get_room(room_name)
    spawn = episode_spawn(room, seed, episode)
    assert spawn_rule(room, load_robot(DEFAULT_ROBOT)).robot_fits(*spawn.robot)
    assert math.isfinite(ShortestPaths(room).length(spawn.robot[:2], spawn.goal))
