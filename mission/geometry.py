"""Plane polygons for the site and its no-fly zones: validity, convex pieces, clearances, routes.

Pure functions over numpy arrays in local metres (x east, y north). A polygon is (K, 2), an open
ring (the first vertex is not repeated). The optimisers keep paths out of a zone through its
convex pieces: a point (or segment) outside every piece of a decomposition is outside the zone,
and outside a convex piece is one linear inequality, the separating line through the piece's
point nearest to the current path. That is the linearisation the trajectory programmes use.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

#: Lengths below this are one point (m): far below anything a vehicle resolves, far above round-off.
EPS_M = 1e-6


def signed_area_m2(poly: np.ndarray) -> float:
    """Shoelace area, positive for a counter-clockwise ring."""
    p = np.asarray(poly, float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def as_ccw(poly: np.ndarray) -> np.ndarray:
    """The ring counter-clockwise (the orientation every other function assumes)."""
    p = np.asarray(poly, float)
    return p if signed_area_m2(p) >= 0 else p[::-1].copy()


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def segments_intersect(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Whether segments [a, b] and [c, d] share a point (touching counts), broadcast over leading axes."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)

    def on(p: np.ndarray, q: np.ndarray, r: np.ndarray, cr: np.ndarray) -> np.ndarray:
        # r on segment [p, q] given that it is collinear with it
        return (np.abs(cr) <= 1e-12 * (1 + np.abs(p).max())) & (
            (np.minimum(p[..., 0], q[..., 0]) - 1e-12 <= r[..., 0]) & (r[..., 0] <= np.maximum(p[..., 0], q[..., 0]) + 1e-12)
            & (np.minimum(p[..., 1], q[..., 1]) - 1e-12 <= r[..., 1]) & (r[..., 1] <= np.maximum(p[..., 1], q[..., 1]) + 1e-12)
        )

    return proper | on(c, d, a, d1) | on(c, d, b, d2) | on(a, b, c, d3) | on(a, b, d, d4)


def self_intersection(poly: np.ndarray) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges (0-based: edge i runs from vertex i to i + 1) that
    meet, or None when the ring is simple. Repeated vertices count as a meeting."""
    p = np.asarray(poly, float)
    k = len(p)
    a, b = p, np.roll(p, -1, axis=0)
    for i in range(k):
        for j in range(i + 1, k):
            if j == i + 1 or (i == 0 and j == k - 1):
                # adjacent edges share their vertex; they still must not fold back onto each other
                if np.linalg.norm(b[i] - a[i]) < EPS_M or np.linalg.norm(b[j] - a[j]) < EPS_M:
                    return (i, j)
                continue
            if segments_intersect(a[i], b[i], a[j], b[j]):
                return (i, j)
    return None


def points_in_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of points (..., 2) against any simple ring (boundary points may go either way)."""
    pts = np.asarray(points, float)
    p = np.asarray(poly, float)
    x, y = pts[..., 0][..., None], pts[..., 1][..., None]
    x0, y0 = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddle = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(straddle & (x < xc), axis=-1) % 2) == 1


def _point_segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from pts (..., 2) to segments a, b (..., 2) broadcast, and the nearest points."""
    ab = b - a
    den = np.maximum((ab**2).sum(-1), 1e-300)
    t = np.clip(((pts - a) * ab).sum(-1) / den, 0.0, 1.0)
    near = a + t[..., None] * ab
    return np.linalg.norm(pts - near, axis=-1), near


def distance_to_polygon_m(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance of points (..., 2) to a simple ring: positive outside, negative inside."""
    pts = np.asarray(points, float)
    p = np.asarray(poly, float)
    d, _ = _point_segment_distance(pts[..., None, :], p, np.roll(p, -1, axis=0))
    dist = d.min(axis=-1)
    return np.where(points_in_polygon(pts, p), -dist, dist)


def _segment_segment(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points between segments [a, b] and [c, d], broadcast: distance, point on the first,
    point on the second. Crossing segments have distance 0 (the points are then not meaningful)."""
    cand = []
    for p, s0, s1, first in ((a, c, d, True), (b, c, d, True), (c, a, b, False), (d, a, b, False)):
        dist, near = _point_segment_distance(p, s0, s1)
        cand.append((dist, np.broadcast_to(p, near.shape) if first else near, near if first else np.broadcast_to(p, near.shape)))
    dist = np.stack([c_[0] for c_ in cand])
    k = np.argmin(dist, axis=0)
    pick = lambda i: np.take_along_axis(np.stack([c_[i] for c_ in cand]), k[None, ..., None], axis=0)[0]  # noqa: E731
    best = np.take_along_axis(dist, k[None], axis=0)[0]
    crossing = segments_intersect(a, b, c, d)
    return np.where(crossing, 0.0, best), pick(1), pick(2)


def segment_edge_distance_m(a: np.ndarray, b: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from segments [a, b] (S, 2) to a ring's edges (S,): 0 where one crosses an edge
    (a segment wholly inside is as far as its nearest edge)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    p = np.asarray(poly, float)
    d, _, _ = _segment_segment(a[:, None], b[:, None], p[None], np.roll(p, -1, axis=0)[None])
    return d.min(axis=1)


def segment_clearance_m(a: np.ndarray, b: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from segments [a, b] (S, 2) to a simple ring's region (S,): 0 when a segment
    enters it (crosses an edge or lies inside)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    p = np.asarray(poly, float)
    dist = segment_edge_distance_m(a, b, p)
    inside = points_in_polygon(a, p) | points_in_polygon(b, p)
    return np.where(inside, 0.0, dist)


def path_clearance_m(path_m: np.ndarray, poly: np.ndarray) -> tuple[float, int]:
    """Least distance of a polyline (T, 2) to a region over all its segments, and the segment
    (0-based) where it is least. A single point is a zero-length segment."""
    pts = np.asarray(path_m, float)
    a, b = (pts[:-1], pts[1:]) if len(pts) > 1 else (pts, pts)
    c = segment_clearance_m(a, b, poly)
    k = int(np.argmin(c))
    return float(c[k]), k


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted(map(tuple, np.asarray(points, float)))
    if len(pts) <= 2:
        return np.asarray(pts, float)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for q in seq:
            while len(out) >= 2 and _cross(np.array(out[-2]), np.array(out[-1]), np.array(q)) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1], float)


def _is_convex(poly: np.ndarray) -> bool:
    p = np.asarray(poly, float)
    return bool(np.all(_cross(p, np.roll(p, -1, axis=0), np.roll(p, -2, axis=0)) >= -1e-9))


def convex_pieces(poly: np.ndarray) -> list[np.ndarray]:
    """A simple ring as the union of convex counter-clockwise rings: ear clipping, then
    Hertel-Mehlhorn (drop every diagonal whose removal leaves both sides convex), which gives at
    most four times the fewest pieces. A convex ring is its own single piece."""
    p = as_ccw(poly)
    if _is_convex(p):
        return [p]
    idx = list(range(len(p)))
    tris: list[list[int]] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * len(p) ** 2:
        guard += 1
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            if _cross(p[i0], p[i1], p[i2]) <= 1e-12:
                continue  # reflex or flat: not an ear
            tri = p[[i0, i1, i2]]
            others = [j for j in idx if j not in (i0, i1, i2)]
            if others and np.any(_in_triangle(p[others], tri)):
                continue
            tris.append([i0, i1, i2])
            idx.pop(k)
            break
        else:
            break  # no ear: numerically degenerate; what is left becomes one piece below
    tris.append(idx)
    pieces = [list(t) for t in tris]
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                cand = _merge(pieces[i], pieces[j])
                if cand is not None and _is_convex(p[cand]):
                    pieces[i] = cand
                    pieces.pop(j)
                    merged = True
                    break
            if merged:
                break
    return [p[q] for q in pieces]


def _in_triangle(pts: np.ndarray, tri: np.ndarray) -> np.ndarray:
    c0 = _cross(tri[0], tri[1], pts)
    c1 = _cross(tri[1], tri[2], pts)
    c2 = _cross(tri[2], tri[0], pts)
    return (c0 >= -1e-12) & (c1 >= -1e-12) & (c2 >= -1e-12)


def _merge(a: list[int], b: list[int]) -> list[int] | None:
    """Two pieces (vertex indices, counter-clockwise) that share an edge, as one ring; else None."""
    for i in range(len(a)):
        u, v = a[i], a[(i + 1) % len(a)]
        for j in range(len(b)):
            if b[j] == v and b[(j + 1) % len(b)] == u:
                ring = a[i + 1 :] + a[: i + 1]  # starts at v, ends at u
                rot = b[j + 1 :] + b[: j + 1]  # starts at u, ends at v
                return ring + rot[1:-1]
    return None


def pockets(site: np.ndarray) -> list[np.ndarray]:
    """The parts of the site's convex hull outside the site: where a path kept inside the hull
    (linear constraints) must also keep out, like a no-fly zone. Empty for a convex site."""
    p = as_ccw(site)
    hull = convex_hull(p)
    on_hull = [int(np.argmin(np.linalg.norm(p - h, axis=1))) for h in hull]
    out = []
    order = sorted(on_hull)
    for i, start in enumerate(order):
        end = order[(i + 1) % len(order)]
        chain = list(range(start, end + 1)) if end > start else list(range(start, len(p))) + list(range(0, end + 1))
        if len(chain) > 2:
            ring = p[chain]
            if abs(signed_area_m2(ring)) > 1e-6:
                out.append(as_ccw(ring))
    return out


def inset_halfplanes(hull: np.ndarray, inset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A convex counter-clockwise ring as A x <= b (one row per edge, unit outward normals),
    moved inward by inset_m."""
    h = as_ccw(hull)
    e = np.roll(h, -1, axis=0) - h
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, (n * h).sum(axis=1) - inset_m


def separating_lines(a: np.ndarray, b: np.ndarray, piece: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For segments [a, b] (S, 2) and a convex counter-clockwise piece: unit normals n (S, 2) and
    offsets c (S,) such that the piece lies in n . x <= c, each segment as far on the other side
    as the nearest points allow. A segment that enters the piece gets the piece's edge it is
    least deep behind (it is pushed out through that edge)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    pc = np.asarray(piece, float)
    q = np.roll(pc, -1, axis=0)
    d, on_seg, on_poly = _segment_segment(a[:, None], b[:, None], pc[None], q[None])
    k = np.argmin(d, axis=1)
    rows = np.arange(len(a))
    dist = d[rows, k]
    vec = on_seg[rows, k] - on_poly[rows, k]
    inside = points_in_polygon(a, pc) | points_in_polygon(b, pc) | (dist <= EPS_M)
    n = vec / np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-300)
    c = (n * on_poly[rows, k]).sum(axis=1)
    if inside.any():
        en, eb = inset_halfplanes(pc, 0.0)  # outward edge normals; the piece is en . x <= eb
        lo = np.minimum(a[inside] @ en.T, b[inside] @ en.T)  # (S', E)
        j = np.argmax(lo - eb[None], axis=1)  # least penetration
        n[inside] = en[j]
        c[inside] = eb[j]
    return n, c


def mitre_offset(piece: np.ndarray, distance_m: float) -> np.ndarray:
    """The vertices of a convex counter-clockwise piece pushed out to `distance_m` from both
    adjacent edges' lines (each at least that far from the piece)."""
    n, _ = inset_halfplanes(piece, 0.0)
    n_prev = np.roll(n, 1, axis=0)
    s = n + n_prev
    return np.asarray(piece, float) + distance_m * s / (1.0 + (n * n_prev).sum(axis=1))[:, None]


def shortest_route(
    a: np.ndarray,
    b: np.ndarray,
    obstacles: list[np.ndarray],
    clearance_m: float | np.ndarray,
    hull_halfplanes: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray | None:
    """Shortest polyline from a to b keeping clearance_m (one, or one per obstacle) from every
    convex obstacle (and inside the half-planes A x <= b, if given): a visibility graph over the
    obstacles' mitred corners, Dijkstra on it. Returns (K, 2) from a to b, or None when no route
    exists."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    clearance_m = np.broadcast_to(np.asarray(clearance_m, float), (len(obstacles),))
    corners = [mitre_offset(o, c * 1.001 + 1e-3) for o, c in zip(obstacles, clearance_m)]
    nodes = [a, b] + [v for c in corners for v in c]
    pts = np.asarray(nodes, float)
    keep = np.ones(len(pts), bool)
    keep[2:] = _clear(pts[2:], pts[2:], obstacles, clearance_m) & _inside(pts[2:], hull_halfplanes)
    pts = pts[keep]
    n = len(pts)
    i, j = np.triu_indices(n, 1)
    ok = _clear(pts[i], pts[j], obstacles, clearance_m)
    length = np.linalg.norm(pts[i] - pts[j], axis=1)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for u, v, w in zip(i[ok], j[ok], length[ok]):
        adj[u].append((v, w))
        adj[v].append((u, w))
    dist = np.full(n, math.inf)
    prev = np.full(n, -1)
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        du, u = heapq.heappop(heap)
        if du > dist[u]:
            continue
        if u == 1:
            break
        for v, w in adj[u]:
            if du + w < dist[v]:
                dist[v], prev[v] = du + w, u
                heapq.heappush(heap, (du + w, v))
    if not math.isfinite(dist[1]):
        return None
    route = [1]
    while route[-1] != 0:
        route.append(int(prev[route[-1]]))
    return pts[route[::-1]]


def _clear(a: np.ndarray, b: np.ndarray, obstacles: list[np.ndarray], clearance_m: np.ndarray) -> np.ndarray:
    ok = np.ones(len(a), bool)
    for o, c in zip(obstacles, clearance_m):
        ok &= segment_clearance_m(a, b, o) >= c * (1 - 1e-9)
    return ok


def _inside(pts: np.ndarray, halfplanes: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    if halfplanes is None:
        return np.ones(len(pts), bool)
    n, c = halfplanes
    return np.all(pts @ n.T <= c[None] + 1e-9, axis=1)


__all__ = [
    "as_ccw",
    "convex_hull",
    "convex_pieces",
    "distance_to_polygon_m",
    "inset_halfplanes",
    "mitre_offset",
    "path_clearance_m",
    "pockets",
    "points_in_polygon",
    "segment_clearance_m",
    "segment_edge_distance_m",
    "segments_intersect",
    "self_intersection",
    "separating_lines",
    "shortest_route",
    "signed_area_m2",
]
