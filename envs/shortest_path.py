"""Obstacle-aware shortest path lengths, for the path-deviation metric.

A visibility graph over the free space of a disc robot of radius equal to the
robot's clearance (its spec's; by default its half-width, the narrowest it can pass,
moving sideways or forwards):
obstacles and walls are grown by that radius with shapely, the corners of the
free region are the graph's nodes, and two points are joined when the straight
segment between them stays inside the free region. The shortest path between
two points of a polygonal free space runs through such corners, so the length
is exact for the grown polygons. networkx runs Dijkstra.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import LineString, Point, box
from shapely.ops import unary_union

from .room import RoomSpec


class ShortestPaths:
    """Shortest obstacle-aware path lengths between points of one room."""

    def __init__(self, room: RoomSpec, clearance: float | None = None):
        """`clearance`: the robot's (`RobotSpec.clearance`); None takes the shipped presets' robot's."""
        if clearance is None:
            from .preset import DEFAULT_ROBOT
            from .robots import load_robot

            clearance = load_robot(DEFAULT_ROBOT).clearance
        hx, hy = room.interior[0] / 2, room.interior[1] / 2
        # Spheres become 16-gons drawn around (not inside) the grown circle.
        ring = 1.0 / math.cos(math.pi / 16)
        grown = unary_union(
            [b.footprint().buffer(clearance, join_style="mitre") for b in room.boxes]
            + [Point(s.center[:2]).buffer((s.radius + clearance) * ring, quad_segs=4) for s in room.spheres]
        )
        self.free = box(-hx + clearance, -hy + clearance, hx - clearance, hy - clearance).difference(grown)
        # A hair of slack so segments along the free region's own edges count as inside.
        self._free_tol = self.free.buffer(1e-6)
        shapely.prepare(self._free_tol)
        parts = list(getattr(self.free, "geoms", [self.free]))
        corners = []
        for part in parts:
            for ring in [part.exterior, *part.interiors]:
                corners.extend(ring.coords[:-1])
        self.corners = np.unique(np.round(np.asarray(corners), 9), axis=0)
        self.graph = nx.Graph()
        n = len(self.corners)
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        ij = np.array(pairs, np.int64).reshape(-1, 2)
        segments = shapely.linestrings(np.stack([self.corners[ij[:, 0]], self.corners[ij[:, 1]]], axis=1))
        visible = shapely.contains(self._free_tol, segments)
        for (i, j), ok in zip(pairs, visible, strict=True):
            if ok:
                self.graph.add_edge(i, j, weight=float(np.hypot(*(self.corners[i] - self.corners[j]))))

    def _visible_from(self, p: np.ndarray) -> np.ndarray:
        # One vectorised call: building LineStrings one by one cost ~10 % of an evaluation.
        segments = shapely.linestrings(np.stack([np.broadcast_to(p, self.corners.shape), self.corners], axis=1))
        return np.flatnonzero(shapely.contains(self._free_tol, segments))

    def length(self, start, goal) -> float:
        """Length of the shortest collision-free path from `start` to `goal` (inf if none)."""
        start, goal = np.asarray(start, np.float64)[:2], np.asarray(goal, np.float64)[:2]
        if self._free_tol.contains(LineString([start, goal])):
            return float(np.hypot(*(goal - start)))
        g = self.graph
        try:
            for name, p in (("start", start), ("goal", goal)):
                g.add_node(name)
                for i in self._visible_from(p):
                    g.add_edge(name, int(i), weight=float(np.hypot(*(self.corners[i] - p))))
            return float(nx.dijkstra_path_length(g, "start", "goal"))
        except nx.NetworkXNoPath:
            return math.inf
        finally:
            g.remove_nodes_from(["start", "goal"])
