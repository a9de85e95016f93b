"""Where the planned paths may not go: the no-fly zones and the outside of the site, as the
optimisers use them.

Non-convex free space is handled by convex pieces and linearisation (docs/planner.md, No-fly
zones): every zone is split into convex pieces (mission.geometry.convex_pieces), and so are the
parts of the site's convex hull outside a non-convex site ("pockets"); the hull itself, shrunk
by the margin, is a set of fixed half-planes. A path segment is kept out of a piece by putting
both its ends on the far side of one line, the separating line through the piece's point
nearest to the segment at the current iterate. That line's half-plane is convex, holds the
current segment (so each step stays feasible and the SCA stays monotone), and is updated every
iteration, so the path can slide along a zone's edge and round its corners. A decomposition of
the free space into convex cells was the alternative; it needs a choice of cell per slot, a
combinatorial problem of its own, where the separating lines follow the iterate for free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mission.errors import InfeasibleError
from mission.geometry import (
    as_ccw,
    convex_hull,
    convex_pieces,
    distance_to_polygon_m,
    inset_halfplanes,
    pockets,
    segment_clearance_m,
    separating_lines,
    shortest_route,
)
from mission.scenario import Scenario

SITE = "the site boundary"


@dataclass(frozen=True, kw_only=True)
class Keepout:
    """pieces: convex counter-clockwise rings to keep out of, each `clearance_m` away and owned by
    a zone (`owner`, its name) or the site's outside; hull_n (H, 2), hull_c (H,): the site's
    hull shrunk by its clearance, n . x <= c."""

    pieces: tuple[np.ndarray, ...]
    clearance_m: np.ndarray
    owner: tuple[str, ...]
    hull_n: np.ndarray
    hull_c: np.ndarray

    @property
    def count(self) -> int:
        return len(self.pieces)

    def inside_hull(self, points_m: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
        return np.all(np.asarray(points_m) @ self.hull_n.T <= self.hull_c[None] + tol_m, axis=-1)

    def hull_within(self, points_m: np.ndarray, reach_m: float) -> bool:
        """Whether anything within reach_m of the points can be outside the (shrunk) hull."""
        gap = self.hull_c[None] - np.asarray(points_m) @ self.hull_n.T
        return bool(gap.min(initial=np.inf) < reach_m)

    def clearances_m(self, path_m: np.ndarray) -> np.ndarray:
        """Each segment's distance to each piece (P, T - 1), for a polyline (T, 2)."""
        p = np.asarray(path_m, float)
        if not self.pieces:
            return np.zeros((0, max(len(p) - 1, 0)))
        return np.stack([segment_clearance_m(p[:-1], p[1:], q) for q in self.pieces])

    def shortfall_m(self, path_m: np.ndarray) -> float:
        """How far the polyline comes inside any piece's clearance or outside the hull (0: clear)."""
        p = np.asarray(path_m, float)
        worst = 0.0
        if self.pieces and len(p) > 1:
            worst = float(np.max(self.clearance_m[:, None] - self.clearances_m(p), initial=0.0))
        out = float(np.max(p @ self.hull_n.T - self.hull_c[None], initial=0.0))
        return max(worst, out)

    def linearise(self, path_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Separating lines for every segment of path_m (T, 2) and piece: normals (P, T - 1, 2) and
        offsets (P, T - 1) such that n . x >= c keeps a segment's ends (hence the segment) the
        piece's clearance out of it."""
        p = np.asarray(path_m, float)
        k = len(p) - 1
        normals = np.zeros((self.count, k, 2))
        offsets = np.zeros((self.count, k))
        for i, q in enumerate(self.pieces):
            n, c = separating_lines(p[:-1], p[1:], q)
            normals[i], offsets[i] = n, c + self.clearance_m[i]
        return normals, offsets

    def violations(self, path_m: np.ndarray, tol_m: float = 1e-6) -> list[tuple[str, float, int]]:
        """(owner, least clearance, segment) for each owner a polyline comes closer to than its
        clearance less tol_m, the worst first."""
        p = np.asarray(path_m, float)
        out: dict[str, tuple[float, float, int]] = {}
        if self.pieces and len(p) > 1:
            cl = self.clearances_m(p)
            for i, name in enumerate(self.owner):
                k = int(np.argmin(cl[i]))
                short = self.clearance_m[i] - cl[i, k]
                if short > tol_m and (name not in out or short > out[name][0]):
                    out[name] = (short, float(cl[i, k]), k)
        over = p @ self.hull_n.T - self.hull_c[None]
        if over.size and over.max() > tol_m:
            k = int(np.unravel_index(np.argmax(over), over.shape)[0])
            out[SITE] = (float(over.max()), -float(over.max()), k)
        return [(name, v[1], v[2]) for name, v in sorted(out.items(), key=lambda kv: -kv[1][0])]

    def route(self, a: np.ndarray, b: np.ndarray, extra_m: float = 0.0) -> np.ndarray | None:
        """Shortest polyline from a to b clear of every piece by its clearance plus extra_m, inside
        the hull; None when there is none."""
        if not self.pieces:
            return np.vstack([a, b]).astype(float)
        return shortest_route(np.asarray(a, float), np.asarray(b, float), list(self.pieces), self.clearance_m + extra_m, (self.hull_n, self.hull_c))

    def push_out(self, point_m: np.ndarray, extra_m: float = 0.0) -> np.ndarray:
        """A point moved the least way to clear every piece (by its clearance plus extra_m)."""
        p = np.asarray(point_m, float).copy()
        for _ in range(10):
            moved = False
            for i, q in enumerate(self.pieces):
                n, c = separating_lines(p[None], p[None], q)
                need = self.clearance_m[i] + extra_m
                gap = float(n[0] @ p - c[0])
                if gap < need:
                    p = p + (need * 1.001 - gap) * n[0]
                    moved = True
            if not moved:
                break
        return p


def passing_room_m(scenario: Scenario) -> float:
    """What UAV 1 keeps from a zone beyond the auxiliaries' own clearance: room for an auxiliary
    to pass between it and the zone (the separation and both tracking margins). Without it UAV 1
    hugs a zone's corner and an auxiliary on that side is squeezed between them: the
    auxiliaries' programme cannot move it round UAV 1 (a linearisation keeps each on its side),
    and the arducopter preset with one zone was left 9 m short of the zone's clearance."""
    if scenario.uavs.count < 3:
        return 0.0
    return scenario.uavs.min_separation_m + 2 * scenario.uavs.tracking_margin_m


def collector_keepout(scenario: Scenario) -> Keepout:
    """UAV 1's keep-out set: every clearance widened by passing_room_m."""
    return keepout(scenario, extra_m=passing_room_m(scenario))


def keepout(scenario: Scenario, *, extra_m: float = 0.0) -> Keepout:
    """The keep-out set the plan is made to: each zone's margin (and the site's fence margin)
    plus uavs.tracking_margin_m, for the thinned missions' and the copters' deviations from the
    plan (and extra_m). A clearance is cut to what the launch and landing points have
    (validation keeps that at least the margin), so the fixed ends never make the programme
    infeasible."""
    track = scenario.uavs.tracking_margin_m + extra_m
    ends = np.vstack([scenario.launch_points_m(), scenario.landing_points_m()])
    site = as_ccw(scenario.site_polygon_m())
    site_clear = scenario.area.fence_margin_m + track
    hull = convex_hull(site)
    hn, hc = inset_halfplanes(hull, 0.0)
    ends_in = float(np.min(hc[None] - ends @ hn.T))
    hull_c = hc - min(site_clear, ends_in * (1 - 1e-6))
    pieces: list[np.ndarray] = []
    clear: list[float] = []
    owner: list[str] = []
    for z in scenario.nofly_zones():
        poly = np.asarray(z.vertices_m, float)
        want = z.margin_m + track
        have = float(np.min(distance_to_polygon_m(ends, poly)))
        for q in convex_pieces(poly):
            pieces.append(q)
            clear.append(min(want, have * (1 - 1e-6)))
            owner.append(z.name)
    for q in pockets(site):
        have = float(np.min(distance_to_polygon_m(ends, q)))
        for r in convex_pieces(q):
            pieces.append(r)
            clear.append(min(site_clear, have * (1 - 1e-6)))
            owner.append(SITE)
    return Keepout(pieces=tuple(pieces), clearance_m=np.asarray(clear, float), owner=tuple(owner), hull_n=hn, hull_c=hull_c)


def routed(ko: Keepout, points_m: np.ndarray, *, what: str, extra_m: float = 0.0) -> np.ndarray:
    """A polyline through points_m (K, 2) in order, each leg the shortest route around the
    keep-out set. Raises InfeasibleError naming the leg and the zones when one has no route."""
    out = [np.asarray(points_m[0], float)]
    for k in range(1, len(points_m)):
        leg = ko.route(out[-1], points_m[k], extra_m)
        if leg is None:
            names = sorted(set(ko.owner))
            raise InfeasibleError(
                f"no-fly zones: no path from {what} point {k} to point {k + 1} keeps clear of "
                + ", ".join(f"'{n}'" if n != SITE else n for n in names)
                + " inside the site; a zone cuts the site in two: move or shrink it, or lower its margin_m"
            )
        out.extend(leg[1:])
    return np.asarray(out)


__all__ = ["SITE", "Keepout", "collector_keepout", "keepout", "passing_room_m", "routed"]
