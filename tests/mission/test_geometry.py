"""Plane polygons: every answer checked against geometry worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission import geometry as g

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
# An L: the 10 x 10 square without its top-right 8 x 8 corner (area 100 - 64 = 36).
ELL = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 2.0], [2.0, 2.0], [2.0, 10.0], [0.0, 10.0]])


def test_area_orientation_and_ccw() -> None:
    assert g.signed_area_m2(SQUARE) == pytest.approx(100.0)
    assert g.signed_area_m2(SQUARE[::-1]) == pytest.approx(-100.0)
    assert g.signed_area_m2(g.as_ccw(SQUARE[::-1])) == pytest.approx(100.0)
    assert g.signed_area_m2(ELL) == pytest.approx(36.0)


def test_self_intersection_finds_the_crossing_edges() -> None:
    assert g.self_intersection(SQUARE) is None
    assert g.self_intersection(ELL) is None
    bowtie = np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]])
    # edge 0 (v0 -> v1) crosses edge 2 (v2 -> v3) at (5, 5)
    assert g.self_intersection(bowtie) == (0, 2)
    repeated = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    assert g.self_intersection(repeated) is not None


def test_points_in_polygon_and_signed_distance() -> None:
    pts = np.array([[1.0, 1.0], [5.0, 5.0], [1.0, 9.0], [-3.0, 0.0], [13.0, 14.0]])
    assert g.points_in_polygon(pts, ELL).tolist() == [True, False, True, False, False]
    d = g.distance_to_polygon_m(pts, ELL)
    # (1, 1): 1 m from the edges x = 0 and y = 0, inside; (5, 5): 3 m from the inner edges x = 2
    # and y = 2; (-3, 0): 3 m out; (13, 14): to the corner (10, 2) is sqrt(9 + 144), to (2, 10)
    # sqrt(121 + 16), the nearer.
    assert d == pytest.approx([-1.0, 3.0, -1.0, 3.0, math.sqrt(121 + 16)])


def test_convex_pieces_cover_the_polygon_exactly() -> None:
    assert len(g.convex_pieces(SQUARE)) == 1
    pieces = g.convex_pieces(ELL)
    assert len(pieces) == 2  # an L needs two convex parts; ear clipping alone gives four triangles
    assert sum(g.signed_area_m2(p) for p in pieces) == pytest.approx(36.0)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 11, (2000, 2))
    in_union = np.zeros(len(pts), bool)
    for p in pieces:
        assert np.all(g._cross(p, np.roll(p, -1, 0), np.roll(p, -2, 0)) >= -1e-9)  # convex, ccw
        in_union |= g.points_in_polygon(pts, p)
    assert np.array_equal(in_union, g.points_in_polygon(pts, ELL))


def test_pockets_are_the_hull_minus_the_site() -> None:
    assert g.pockets(SQUARE) == []
    (pocket,) = g.pockets(ELL)
    # the missing 8 x 8 corner less the triangle the hull cuts off: the triangle (2,2) (10,2) (2,10)
    assert abs(g.signed_area_m2(pocket)) == pytest.approx(32.0)


def test_segment_clearance() -> None:
    a = np.array([[-5.0, 5.0], [-5.0, -3.0], [2.0, 2.0]])
    b = np.array([[-1.0, 5.0], [15.0, -3.0], [3.0, 3.0]])
    # 1 m left of the square; 3 m under it; inside it
    assert g.segment_clearance_m(a, b, SQUARE) == pytest.approx([1.0, 3.0, 0.0])
    crossing = g.segment_clearance_m(np.array([[-5.0, 5.0]]), np.array([[15.0, 5.0]]), SQUARE)
    assert crossing[0] == 0.0


def test_separating_lines_hold_the_piece_on_one_side() -> None:
    a = np.array([[-5.0, 5.0], [20.0, 20.0], [4.0, 5.0]])
    b = np.array([[-1.0, 6.0], [30.0, 12.0], [6.0, 5.0]])
    n, c = g.separating_lines(a, b, SQUARE)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    for k in range(3):
        assert np.all(SQUARE @ n[k] <= c[k] + 1e-9)  # the piece lies on its side
    # the two outside segments lie beyond, as far as their nearest point
    assert min(a[0] @ n[0], b[0] @ n[0]) - c[0] == pytest.approx(1.0)
    # (20, 20) is the segment's nearest point, to the corner (10, 10)
    assert min(a[1] @ n[1], b[1] @ n[1]) - c[1] == pytest.approx(math.hypot(10.0, 10.0))
    # the inside one is pushed out through the nearest edge: y = 10 is 5 m away, as are x = 0... any
    # edge 4-6 m away; it is the least deep, so the ends' depth behind it is 5 m
    assert c[2] - min(a[2] @ n[2], b[2] @ n[2]) == pytest.approx(5.0)


def test_shortest_route_goes_round_with_the_clearance() -> None:
    box = np.array([[400.0, -50.0], [600.0, -50.0], [600.0, 50.0], [400.0, 50.0]])
    route = g.shortest_route(np.array([0.0, 0.0]), np.array([1000.0, 0.0]), [box], 10.0)
    assert route is not None
    clear, _ = g.path_clearance_m(route, box)
    assert clear >= 10.0
    # The optimum hugs the box at 10 m: corners (390, +-60) and (610, +-60); its length by hand.
    want = 2 * math.hypot(390.0, 60.0) + 220.0
    assert float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum()) == pytest.approx(want, rel=2e-4)
    # Nothing in the way: the straight line.
    assert len(g.shortest_route(np.array([0.0, 100.0]), np.array([1000.0, 100.0]), [box], 10.0)) == 2


def test_no_route_when_a_wall_closes_the_way() -> None:
    wall = np.array([[400.0, -500.0], [450.0, -500.0], [450.0, 500.0], [400.0, 500.0]])
    hull = g.inset_halfplanes(np.array([[-100.0, -300.0], [1100.0, -300.0], [1100.0, 300.0], [-100.0, 300.0]]), 0.0)
    assert g.shortest_route(np.array([0.0, 0.0]), np.array([1000.0, 0.0]), [wall], 10.0, hull) is None


def test_mitre_offset_keeps_the_distance() -> None:
    out = g.mitre_offset(SQUARE, 2.0)
    assert out.tolist() == [[-2.0, -2.0], [12.0, -2.0], [12.0, 12.0], [-2.0, 12.0]]
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 1.0]])
    assert np.all(g.distance_to_polygon_m(g.mitre_offset(tri, 3.0), tri) >= 3.0 - 1e-9)
