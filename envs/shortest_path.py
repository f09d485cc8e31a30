"""Obstacle-aware shortest path lengths, for the path-deviation metric: an exact tangent graph.

The model: a disc of radius equal to the robot's clearance (its spec's; by default its half-width, the
narrowest it can pass, moving sideways or forwards; the collider contains that disc at every heading, so every pose the collider
accepts is free for it). Its centre may go wherever its distance to every box and sphere is at
least that radius and the walls are that far away: the obstacles grown by the disc, their true
Minkowski sums (rounded corners, not mitred ones).

The shortest path in that free space is made of straight segments tangent to the circles of the
grown boundary (a circle of the disc's radius about every box corner, one of radius sphere + disc
about every sphere) and of arcs along those circles. The graph holds every free common tangent of
two circles and every free arc between consecutive tangent points of a circle; the distances between
all its nodes are computed once per room (scipy's Dijkstra). A query adds the tangents from the
start and from the goal and the arcs from their tangent points to the nearest nodes, and takes the
best combination. Every test is exact (analytic circle intersections; shapely's exact
segment-polygon distance) up to a tolerance of 1e-9 m, so the length is exact for the model.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from .room import RoomSpec

TOL = 1e-9
"""Metres: a point or segment this close to a grown obstacle's boundary counts as free."""
_ATOL = 1e-9
"""Radians: angular slack of the arc tests."""
_TAU = 2 * math.pi


class ShortestPaths:
    """Shortest obstacle-aware path lengths between points of one room (see the module docstring)."""

    def __init__(self, room: RoomSpec, clearance: float | None = None):
        """`clearance`: the robot's (`RobotSpec.clearance`); None takes the shipped presets' robot's."""
        if clearance is None:
            from .preset import DEFAULT_ROBOT
            from .robots import load_robot

            clearance = load_robot(DEFAULT_ROBOT).clearance
        r = self.r = float(clearance)
        hx, hy = room.interior[0] / 2, room.interior[1] / 2
        self._lo, self._hi = np.array([-hx + r, -hy + r]), np.array([hx - r, hy - r])
        # Boxes as counter-clockwise corner rings; every edge once, with its box.
        rings = []
        for b in room.boxes:
            ring = b.footprint().exterior
            v = np.asarray(ring.coords[:-1], np.float64)
            rings.append(v if shapely.is_ccw(ring) else v[::-1])
        self._rings = rings
        self._e0 = np.concatenate(rings) if rings else np.zeros((0, 2))
        self._e1 = np.concatenate([np.roll(v, -1, axis=0) for v in rings]) if rings else np.zeros((0, 2))
        self._edge_box = np.concatenate([np.full(len(v), i) for i, v in enumerate(rings)]) if rings \
            else np.zeros(0, np.int64)
        self._box_start = np.cumsum([0] + [len(v) for v in rings]).astype(np.int64)  # box i: edges [i], [i+1]
        # Each box's bounding circle grown by r: a segment farther from its centre cannot come near the box.
        self._box_c = np.array([v.mean(axis=0) for v in rings], np.float64).reshape(-1, 2)
        self._box_r = np.array([np.hypot(*(v - v.mean(axis=0)).T).max() + r for v in rings], np.float64)
        self._sphere_c = np.array([s.center[:2] for s in room.spheres], np.float64).reshape(-1, 2)
        self._sphere_r = np.array([s.radius + r for s in room.spheres], np.float64)
        self.centres = np.concatenate([self._e0, self._sphere_c])
        self.radii = np.concatenate([np.full(len(self._e0), r), self._sphere_r])
        blocked = [self._blocked_intervals(k) for k in range(len(self.centres))]
        width = max([len(b) for b in blocked], default=0)
        self._blocked = np.full((len(blocked), max(1, width), 2), np.nan)  # NaN rows block nothing
        for k, b in enumerate(blocked):
            self._blocked[k, : len(b)] = b
        self._build_graph()

    # -- exact free-space tests ---------------------------------------------------------

    def clear(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (N, 2) is free for the disc's centre."""
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 2))
        return self.segments_clear(p, p)

    def segments_clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each straight segment a[i]-b[i] stays in the free space."""
        b = np.ascontiguousarray(np.asarray(b, np.float64).reshape(-1, 2))
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float64).reshape(-1, 2), b.shape))
        return _segments_clear(a, b, self._lo, self._hi, self._e0, self._e1, self._box_start, self._box_c,
                               self._box_r, self._sphere_c, self._sphere_r, self.r, TOL)

    def _blocked_intervals(self, k: int) -> np.ndarray:
        """The angles (M, 2), lo < hi within [0, 2 pi), at which circle k runs inside a grown obstacle.

        Breakpoints are where the circle crosses a grown obstacle's boundary (offset edges, corner
        circles, sphere circles, the walls' lines) or touches it; between two breakpoints the circle is
        wholly inside or wholly outside, which its midpoint tells.
        """
        c, rho, r = self.centres[k], self.radii[k], self.r
        angles = [0.0]
        for v in self._rings:
            e = np.roll(v, -1, axis=0) - v
            normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(*e.T)[:, None]  # out of a CCW ring
            for p0, p1, n in zip(v, np.roll(v, -1, axis=0), normal, strict=True):
                angles += _circle_segment_angles(c, rho, p0 + r * n, p1 + r * n)
                angles.append(math.atan2(n[1], n[0]))  # a corner circle meets its box's edges here
            for q in v:
                angles += _circle_circle_angles(c, rho, q, r)
        for q, s in zip(self._sphere_c, self._sphere_r, strict=True):
            angles += _circle_circle_angles(c, rho, q, s)
        for axis in (0, 1):
            for bound in (self._lo[axis], self._hi[axis]):
                angles += _circle_line_angles(c, rho, axis, bound)
        a = np.unique(np.mod(angles, _TAU))
        hi = np.append(a[1:], a[0] + _TAU)
        mid = (a + hi) / 2
        inside = ~self.clear(c + rho * np.stack([np.cos(mid), np.sin(mid)], axis=1))
        return np.stack([a[inside], hi[inside]], axis=1)

    def _arcs_clear(self, ks: np.ndarray, start: np.ndarray, sweep: np.ndarray) -> np.ndarray:
        """Whether the counter-clockwise arcs of circles `ks` from `start` through `sweep` (radians) are free."""
        blocked = self._blocked[np.asarray(ks, np.int64)]
        lo = np.mod(blocked[:, :, 0] - start[:, None], _TAU)  # each blocked interval, from the arc's start
        width = blocked[:, :, 1] - blocked[:, :, 0]
        s = sweep[:, None]
        hit = ((lo < s - _ATOL) & (lo + width > _ATOL)) | (lo + width > _TAU + _ATOL)
        return ~hit.any(axis=1)

    # -- the graph ----------------------------------------------------------------------

    def _build_graph(self) -> None:
        n = len(self.centres)
        i, j = np.triu_indices(n, 1)
        pts, circles = [], []  # per candidate tangent: its two ends and their circles
        for sign in (1.0, -1.0):  # outer, inner
            for turn in (1.0, -1.0):
                p, q, ok = _bitangents(self.centres[i], self.radii[i], self.centres[j], sign * self.radii[j], turn)
                pts.append(np.stack([p[ok], q[ok]], axis=1))
                circles.append(np.stack([i[ok], j[ok]], axis=1))
        pts = np.concatenate(pts) if pts else np.zeros((0, 2, 2))
        circles = np.concatenate(circles) if circles else np.zeros((0, 2), np.int64)
        free = self.segments_clear(pts[:, 0], pts[:, 1])
        ends_free = self.clear(pts.reshape(-1, 2)).reshape(-1, 2).all(axis=1)
        pts, circles = pts[free & ends_free], circles[free & ends_free]
        self.nodes = pts.reshape(-1, 2)
        self.node_circle = circles.reshape(-1)
        rel = self.nodes - self.centres[self.node_circle]
        self.node_angle = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), _TAU)
        m = len(self.nodes)
        rows = [np.arange(0, m, 2)]
        cols = [np.arange(1, m, 2)]
        weights = [np.hypot(*(pts[:, 1] - pts[:, 0]).T)]
        # Per circle: its nodes by angle, each joined to the next counter-clockwise along a free arc.
        self._circle_nodes: list[np.ndarray] = []
        for k in range(len(self.centres)):
            idx = np.flatnonzero(self.node_circle == k)
            idx = idx[np.argsort(self.node_angle[idx], kind="stable")]
            self._circle_nodes.append(idx)
            if len(idx) < 2:
                continue
            nxt = np.roll(idx, -1)
            sweep = np.mod(self.node_angle[nxt] - self.node_angle[idx], _TAU)
            ok = self._arcs_clear(np.full(len(idx), k), self.node_angle[idx], sweep)
            rows.append(idx[ok])
            cols.append(nxt[ok])
            weights.append(self.radii[k] * sweep[ok])
        self._sorted = np.concatenate([np.zeros(0, np.int64), *self._circle_nodes])  # node ids by (circle, angle)
        self._count = np.array([len(i) for i in self._circle_nodes], np.int64)
        self._offset = np.concatenate([[0], np.cumsum(self._count)[:-1]]).astype(np.int64)
        self._key = self.node_circle[self._sorted] * 8.0 + self.node_angle[self._sorted]  # angles < 8
        rows, cols, weights = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
        # An explicit zero-length edge must survive the sparse matrix: a tiny positive weight stands in.
        graph = coo_matrix((np.maximum(weights, 1e-300), (rows, cols)), shape=(m, m)).tocsr()
        self.dist = shortest_path(graph, method="D", directed=False) if m else np.zeros((0, 0))

    def _attach(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where a point joins the graph: the nodes it reaches by a free tangent and a free arc, at what
        cost, and its tangent points themselves (rows: circle, angle, length of the tangent)."""
        rel = p - self.centres
        d = np.hypot(rel[:, 0], rel[:, 1])
        ks = np.flatnonzero(d > self.radii + TOL)
        base = np.arctan2(rel[ks, 1], rel[ks, 0])
        half = np.arccos(np.clip(self.radii[ks] / d[ks], -1.0, 1.0))
        ks = np.concatenate([ks, ks])
        theta = np.mod(np.concatenate([base + half, base - half]), _TAU)
        t = self.centres[ks] + self.radii[ks, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
        ok = self.segments_clear(p, t)  # p is free, so this also finds a tangent point inside an obstacle
        ks, theta, t = ks[ok], theta[ok], t[ok]
        cost = np.hypot(*(t - p).T)
        tangents = np.stack([ks, theta, cost], axis=1)
        on = self._count[ks] > 0  # circles without nodes lead nowhere but to the other end's tangents
        ks, theta, cost = ks[on], theta[on], cost[on]
        count, offset = self._count[ks], self._offset[ks]
        key = ks * 8.0 + theta
        after = offset + (np.searchsorted(self._key, key, side="left") - offset) % count
        before = offset + (np.searchsorted(self._key, key, side="right") - 1 - offset) % count
        ang_a, ang_b = self.node_angle[self._sorted[after]], self.node_angle[self._sorted[before]]
        fwd, back = np.mod(ang_a - theta, _TAU), np.mod(theta - ang_b, _TAU)
        ok_f, ok_b = self._arcs_clear(ks, theta, fwd), self._arcs_clear(ks, ang_b, back)
        rho = self.radii[ks]
        nodes = np.concatenate([self._sorted[after][ok_f], self._sorted[before][ok_b]])
        costs = np.concatenate([(cost + rho * fwd)[ok_f], (cost + rho * back)[ok_b]])
        return nodes, costs, tangents

    def length(self, start, goal) -> float:
        """Length of the shortest free path from `start` to `goal` (inf if there is none, or if an end
        itself is not free)."""
        s, g = np.asarray(start, np.float64)[:2], np.asarray(goal, np.float64)[:2]
        if not self.clear(np.stack([s, g])).all():
            return math.inf
        if self.segments_clear(s, g)[0]:
            return float(np.hypot(*(g - s)))
        ns, cs, ts = self._attach(s)
        ng, cg, tg = self._attach(g)
        best = math.inf
        if len(ns) and len(ng):
            best = float(np.min(cs[:, None] + self.dist[np.ix_(ns, ng)] + cg[None, :]))
        # Both ends tangent to one circle: the arc between their tangent points (no node need lie on it).
        i, j = np.nonzero(ts[:, None, 0] == tg[None, :, 0])
        if len(i):
            k, th_a, th_b = ts[i, 0].astype(np.int64), ts[i, 1], tg[j, 1]
            c = ts[i, 2] + tg[j, 2]
            fwd = np.mod(th_b - th_a, _TAU)
            for first, sweep in ((th_a, fwd), (th_b, _TAU - fwd)):
                ok = self._arcs_clear(k, first, sweep)
                if ok.any():
                    best = min(best, float(np.min(c[ok] + self.radii[k][ok] * sweep[ok])))
        return best


# -- circle geometry ------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _dist_point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    ux, uy, vx, vy = bx - ax, by - ay, px - ax, py - ay
    den = ux * ux + uy * uy
    t = 0.0 if den <= 0.0 else min(1.0, max(0.0, (vx * ux + vy * uy) / den))
    return math.hypot(vx - t * ux, vy - t * uy)


@numba.njit(cache=True, inline="always")
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@numba.njit(cache=True)
def _segments_clear(a, b, lo, hi, e0, e1, box_start, bc, br, sc, sr, r, tol):  # pragma: no cover - compiled
    """Segment a[i]-b[i] is free: its ends inside the walls' rectangle (convex, so the whole segment is),
    at least sr from every sphere centre, and at least r from every box (no crossing of a box edge, no
    end inside a box, and the nearest of the four ends of it and an edge at least r from the other)."""
    n = a.shape[0]
    out = np.ones(n, np.bool_)
    for i in range(n):
        ax, ay, bx, by = a[i, 0], a[i, 1], b[i, 0], b[i, 1]
        if (min(ax, bx) < lo[0] - tol or max(ax, bx) > hi[0] + tol
                or min(ay, by) < lo[1] - tol or max(ay, by) > hi[1] + tol):
            out[i] = False
            continue
        ok = True
        for s in range(sc.shape[0]):
            if _dist_point_segment(sc[s, 0], sc[s, 1], ax, ay, bx, by) < sr[s] - tol:
                ok = False
                break
        for box in range(box_start.shape[0] - 1):
            if not ok:
                break
            if _dist_point_segment(bc[box, 0], bc[box, 1], ax, ay, bx, by) > br[box] + tol:
                continue
            inside = True
            for e in range(box_start[box], box_start[box + 1]):
                cx, cy, dx, dy = e0[e, 0], e0[e, 1], e1[e, 0], e1[e, 1]
                if _orient(cx, cy, dx, dy, ax, ay) <= tol * math.hypot(dx - cx, dy - cy):
                    inside = False
                d = min(_dist_point_segment(ax, ay, cx, cy, dx, dy), _dist_point_segment(bx, by, cx, cy, dx, dy),
                        _dist_point_segment(cx, cy, ax, ay, bx, by), _dist_point_segment(dx, dy, ax, ay, bx, by))
                if d < r - tol or (_orient(ax, ay, bx, by, cx, cy) * _orient(ax, ay, bx, by, dx, dy) < 0
                                   and _orient(cx, cy, dx, dy, ax, ay) * _orient(cx, cy, dx, dy, bx, by) < 0):
                    ok = False
                    break
            if inside:
                ok = False
        out[i] = ok
    return out


def _bitangents(c1: np.ndarray, r1: np.ndarray, c2: np.ndarray, r2: np.ndarray, turn: float):
    """The common tangents of circles (c1, r1) and (c2, |r2|) with unit normal n: touch points c1 + r1 n,
    c2 + r2 n (r2 < 0: an inner tangent), one per `turn` = +-1; ok where it exists."""
    d = c2 - c1
    dist = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = d / dist[:, None]
        cos = (r1 - r2) / dist
    ok = (dist > TOL) & (np.abs(cos) < 1.0)
    sin = np.sqrt(np.clip(1.0 - cos * cos, 0.0, None))
    n = np.stack([u[:, 0] * cos - turn * sin * u[:, 1], u[:, 1] * cos + turn * sin * u[:, 0]], axis=1)
    return c1 + r1[:, None] * n, c2 + r2[:, None] * n, ok & np.isfinite(n).all(axis=1)


def _circle_circle_angles(c: np.ndarray, rho: float, q: np.ndarray, s: float) -> list[float]:
    """Angles on circle (c, rho) where it meets or touches circle (q, s); none for the same circle."""
    d = q - c
    dist = math.hypot(d[0], d[1])
    if dist < TOL or dist > rho + s + TOL or dist < abs(rho - s) - TOL:
        return []
    base = math.atan2(d[1], d[0])
    cos = (rho * rho + dist * dist - s * s) / (2 * rho * dist)
    half = math.acos(min(1.0, max(-1.0, cos)))
    return [base - half, base + half]


def _circle_line_angles(c: np.ndarray, rho: float, axis: int, bound: float) -> list[float]:
    """Angles on circle (c, rho) where coordinate `axis` equals `bound` (touching included)."""
    x = (bound - c[axis]) / rho
    if abs(x) > 1 + TOL:
        return []
    a = math.acos(min(1.0, max(-1.0, x)))  # cos(theta) = x for axis 0, sin(theta) = x for axis 1
    return [a, -a] if axis == 0 else [math.pi / 2 - a, math.pi / 2 + a]


def _circle_segment_angles(c: np.ndarray, rho: float, p0: np.ndarray, p1: np.ndarray) -> list[float]:
    """Angles on circle (c, rho) where it meets or touches segment p0-p1."""
    e = p1 - p0
    f = p0 - c
    a, b, cc = e @ e, 2 * (f @ e), f @ f - rho * rho
    disc = b * b - 4 * a * cc
    if disc < -TOL * a:
        return []
    root = math.sqrt(max(0.0, disc))
    out = []
    for t in ((-b - root) / (2 * a), (-b + root) / (2 * a)):
        if -TOL <= t <= 1 + TOL:
            q = f + t * e
            out.append(math.atan2(q[1], q[0]))
    return out
