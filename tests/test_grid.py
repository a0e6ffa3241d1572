"""The occupancy grid, shortest paths and the camera footprint, on hand-made grids worked out by hand."""

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rl_sar.grid import OccupancyGrid, camera_footprint, coverage_ratio, shortest_path_length

SQ2 = math.sqrt(2.0)


def grid_from(rows, res=1.0, origin=(0.0, 0.0)):
    """A grid from strings, top row printed first ('#' occupied), so pictures read like maps."""
    occ = np.array([[c == "#" for c in row] for row in reversed(rows)], dtype=bool)
    return OccupancyGrid(occ, origin, res)


def centre(grid, iy, ix):
    return tuple(float(c) for c in grid.cell_center(iy, ix))


# --- OccupancyGrid ----------------------------------------------------------------------------------


def test_grid_indexing_and_centres():
    g = OccupancyGrid(np.zeros((3, 4), bool), (-2.0, 10.0), 0.5)
    assert g.shape == (3, 4)
    assert g.bounds == (-2.0, 0.0, 10.0, 11.5)
    assert g.world_to_cell(-2.0, 10.0) == (0, 0)
    assert g.world_to_cell(-0.01, 11.49) == (2, 3)
    assert g.world_to_cell(-1.3, 10.6) == (1, 1)
    assert not g.in_bounds(*g.world_to_cell(0.0, 10.0))
    assert centre(g, 0, 0) == (-1.75, 10.25)
    assert centre(g, 2, 3) == (-0.25, 11.25)
    assert g.free_cells == 12


def test_grid_is_frozen_and_validated():
    occ = np.zeros((2, 2), bool)
    g = OccupancyGrid(occ, (0, 0), 1.0)
    occ[0, 0] = True
    assert g.free_cells == 4  # the grid holds its own copy
    with pytest.raises(ValueError):
        g.occupied[0, 0] = True
    with pytest.raises(ValueError, match="bool"):
        OccupancyGrid(np.zeros((2, 2)), (0, 0), 1.0)
    with pytest.raises(ValueError, match="resolution_m"):
        OccupancyGrid(occ, (0, 0), 0.0)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        OccupancyGrid(np.zeros(3, bool), (0, 0), 1.0)


def test_empty_grid_of_the_arena():
    g = OccupancyGrid.empty((-50, 50, -50, 50), 1.0)
    assert g.shape == (100, 100)
    assert g.origin == (-50.0, -50.0)
    assert g.free_cells == 10_000


def test_inflate_on_a_fine_grid():
    occ = np.zeros((7, 7), bool)
    occ[3, 3] = True
    g = OccupancyGrid(occ, (0, 0), 0.5)
    # Orthogonal neighbours' centres are 0.25 m from the obstacle's square, diagonal ones 0.354 m.
    plus = g.inflate(0.3).occupied
    assert plus.sum() == 5
    assert plus[2, 3] and plus[4, 3] and plus[3, 2] and plus[3, 4] and not plus[2, 2]
    square = g.inflate(0.4).occupied
    assert square.sum() == 9 and square[2:5, 2:5].all()
    assert g.inflate(0.0).occupied.sum() == 1
    # On a 1 m grid a 0.3 m drone fits in any free cell: nothing grows.
    coarse = OccupancyGrid(occ, (0, 0), 1.0)
    assert coarse.inflate(0.3).occupied.sum() == 1
    with pytest.raises(ValueError, match="-1"):
        g.inflate(-1.0)


def test_inflate_at_the_grid_edge():
    occ = np.zeros((3, 3), bool)
    occ[0, 0] = True
    out = OccupancyGrid(occ, (0, 0), 0.5).inflate(0.4).occupied
    assert out.sum() == 4 and out[:2, :2].all()


def test_rasterise_circles():
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, circles=[(0.5, 0.5, 0.2)])
    assert g.occupied.sum() == 1 and g.occupied[0, 0]
    # A trunk on a cell corner touches all four cells around it.
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, circles=[(1.0, 1.0, 0.2)])
    assert g.occupied.sum() == 4 and g.occupied[:2, :2].all()
    # Touching a cell's edge exactly is not overlapping it.
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, circles=[(1.5, 1.5, 0.5)])
    assert g.occupied.sum() == 1


def test_rasterise_rectangles():
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, rectangles=[(1.5, 1.5, 1.0, 0.25, 0.0)])
    assert g.occupied.sum() == 3 and g.occupied[1, :].all()
    # The same box turned by 90 degrees fills the middle column.
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, rectangles=[(1.5, 1.5, 1.0, 0.25, math.pi / 2)])
    assert g.occupied.sum() == 3 and g.occupied[:, 1].all()
    # A unit square turned 45 degrees is a diamond reaching 0.707 m: the centre and its 4 neighbours.
    g = OccupancyGrid.from_shapes((0, 3, 0, 3), 1.0, rectangles=[(1.5, 1.5, 0.5, 0.5, math.pi / 4)])
    assert g.occupied.sum() == 5 and not g.occupied[0, 0] and g.occupied[1, 0] and g.occupied[2, 1]


@settings(max_examples=40, deadline=None)
@given(cx=st.floats(0.5, 5.5), cy=st.floats(0.5, 5.5), hx=st.floats(0.05, 2.0), hy=st.floats(0.05, 2.0),
       yaw=st.floats(-math.pi, math.pi))
def test_rasterised_rectangle_covers_every_point_inside_it(cx, cy, hx, hy, yaw):
    g = OccupancyGrid.from_shapes((0, 6, 0, 6), 0.5, rectangles=[(cx, cy, hx, hy, yaw)])
    u, v = np.meshgrid(np.linspace(-0.999, 0.999, 25), np.linspace(-0.999, 0.999, 25))
    c, s = math.cos(yaw), math.sin(yaw)
    x = cx + c * u * hx - s * v * hy
    y = cy + s * u * hx + c * v * hy
    iy, ix = g.world_to_cell(x.ravel(), y.ravel())
    inside = g.in_bounds(iy, ix)
    assert g.occupied[iy[inside], ix[inside]].all()
    # And nothing is marked farther away than the box's circumradius plus a cell diagonal.
    oy, ox = np.nonzero(g.occupied)
    px, py = g.cell_center(oy, ox)
    assert np.all(np.hypot(px - cx, py - cy) <= math.hypot(hx, hy) + 0.5 * SQ2 / 2 + 1e-9)


# --- shortest paths ---------------------------------------------------------------------------------


def test_straight_corridor():
    g = OccupancyGrid(np.zeros((1, 10), bool), (0, 0), 0.5)
    assert shortest_path_length(g, (0.25, 0.25), (4.75, 0.25)) == pytest.approx(4.5)
    # Any point in the same cells gives the same cell-to-cell length.
    assert shortest_path_length(g, (0.01, 0.4), (4.9, 0.1)) == pytest.approx(4.5)
    assert shortest_path_length(g, (1.2, 0.2), (1.3, 0.3)) == 0.0


def test_open_field_is_octile_distance():
    g = OccupancyGrid(np.zeros((10, 10), bool), (0, 0), 1.0)
    assert shortest_path_length(g, (0.5, 0.5), (3.5, 5.5)) == pytest.approx(3 * SQ2 + 2)
    assert shortest_path_length(g, (9.5, 9.5), (0.5, 0.5)) == pytest.approx(9 * SQ2)


def test_wall_with_a_gap_forces_a_known_detour():
    g = grid_from([
        ".....",
        "..#..",
        "..#..",
        "..#..",
        ".....",
    ])
    # Round the top: (2,0) -diag-> (3,1) -> (4,1) -> (4,2) -> (4,3) -diag-> (3,4) -> (2,4).
    # (3,1) -> (4,2) would cut the wall's corner (3,2), so the second cell costs 1 + 1, not sqrt2.
    assert shortest_path_length(g, centre(g, 2, 0), centre(g, 2, 4)) == pytest.approx(2 * SQ2 + 4)


def test_no_corner_cutting_between_diagonal_obstacles():
    g = grid_from([
        ".#",
        "#.",
    ])
    assert shortest_path_length(g, centre(g, 0, 1), centre(g, 1, 0)) == math.inf
    # One occupied orthogonal cell already forbids the diagonal: two straight steps instead.
    g = grid_from([
        "..",
        "#.",
    ])
    assert shortest_path_length(g, centre(g, 0, 1), centre(g, 1, 0)) == pytest.approx(2.0)
    g = grid_from([
        "..",
        "..",
    ])
    assert shortest_path_length(g, centre(g, 0, 1), centre(g, 1, 0)) == pytest.approx(SQ2)


def test_unreachable_goal_is_inf():
    g = grid_from([
        ".....",
        ".###.",
        ".#.#.",
        ".###.",
        ".....",
    ])
    assert shortest_path_length(g, (0.5, 0.5), (2.5, 2.5)) == math.inf


def test_occupied_start_and_goal_snap_to_the_nearest_free_cell():
    g = grid_from([
        "#....#",
    ])
    # Start in cell 0 snaps to cell 1, goal in cell 5 snaps to cell 4.
    assert shortest_path_length(g, (0.5, 0.5), (5.5, 0.5)) == pytest.approx(3.0)
    full = OccupancyGrid(np.ones((2, 2), bool), (0, 0), 1.0)
    assert shortest_path_length(full, (0.5, 0.5), (1.5, 1.5)) == math.inf


def test_points_outside_the_grid_raise():
    g = OccupancyGrid(np.zeros((3, 3), bool), (0, 0), 1.0)
    with pytest.raises(ValueError, match="outside"):
        shortest_path_length(g, (-0.5, 0.5), (1.5, 1.5))
    with pytest.raises(ValueError, match="goal_xy"):
        shortest_path_length(g, (0.5, 0.5), (1.5, 3.5))


def reference_dijkstra(occ: np.ndarray) -> np.ndarray:
    """Plain Dijkstra from cell (0, 0) with the same move rules, no heuristic, no tricks."""
    ny, nx = occ.shape
    dist = np.full(occ.shape, np.inf)
    dist[0, 0] = 0.0
    heap = [(0.0, 0, 0)]
    while heap:
        d, y, x = heapq.heappop(heap)
        if d > dist[y, x]:
            continue
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                ny_, nx_ = y + dy, x + dx
                if (dy, dx) == (0, 0) or not (0 <= ny_ < ny and 0 <= nx_ < nx) or occ[ny_, nx_]:
                    continue
                if dy and dx and (occ[y + dy, x] or occ[y, x + dx]):
                    continue
                nd = d + (SQ2 if dy and dx else 1.0)
                if nd < dist[ny_, nx_]:
                    dist[ny_, nx_] = nd
                    heapq.heappush(heap, (nd, ny_, nx_))
    return dist


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), density=st.floats(0.0, 0.45))
def test_astar_matches_plain_dijkstra_on_random_grids(seed, density):
    rng = np.random.default_rng(seed)
    occ = rng.random((9, 12)) < density
    occ[0, 0] = False
    g = OccupancyGrid(occ, (0, 0), 0.5)
    ref = reference_dijkstra(occ)
    for iy, ix in zip(*np.nonzero(~occ)):
        got = shortest_path_length(g, centre(g, 0, 0), centre(g, iy, ix))
        if math.isinf(ref[iy, ix]):
            assert got == math.inf
        else:
            assert got == pytest.approx(0.5 * ref[iy, ix])


# --- coverage ---------------------------------------------------------------------------------------


def test_coverage_ratio_of_a_2x2_patch():
    occ = np.zeros((4, 5), bool)
    occ[3, 3:] = True  # 18 free cells
    g = OccupancyGrid(occ, (0, 0), 1.0)
    seen = np.zeros(g.shape, bool)
    seen[0:2, 0:2] = True
    assert coverage_ratio(g, seen) == pytest.approx(4 / 18)
    seen[3, 3] = True  # an occupied cell never counts as observed free space
    assert coverage_ratio(g, seen) == pytest.approx(4 / 18)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        coverage_ratio(g, np.zeros((3, 3), bool))


def test_camera_along_a_corridor_stops_at_a_wall():
    occ = np.zeros((1, 10), bool)
    g = OccupancyGrid(occ, (0, 0), 1.0)
    seen = camera_footprint(g, (0.5, 0.5), 0.0, 60.0, 20.0)
    assert seen.sum() == 10 and seen.all()
    occ[0, 5] = True
    g = OccupancyGrid(occ, (0, 0), 1.0)
    seen = camera_footprint(g, (0.5, 0.5), 0.0, 60.0, 20.0)
    assert seen.sum() == 5
    assert seen[0, :5].all() and not seen[0, 5:].any()
    assert coverage_ratio(g, seen) == pytest.approx(5 / 9)
    # Range cuts the footprint too: centres up to 3 m away.
    seen = camera_footprint(g, (0.5, 0.5), 0.0, 60.0, 3.0)
    assert seen[0].tolist() == [True] * 4 + [False] * 6


def test_camera_footprint_sector_by_hand():
    g = OccupancyGrid(np.zeros((5, 5), bool), (0, 0), 1.0)
    # Camera at the centre of cell (2, 0) looking +x, +-50 deg, 2 m: own cell, the two cells
    # ahead and the two diagonal ones (1.41 m at 45 deg); (1, +-2) and (2, +-1) are 2.24 m away.
    seen = camera_footprint(g, (0.5, 2.5), 0.0, 100.0, 2.0)
    expected = {(2, 0), (2, 1), (2, 2), (1, 1), (3, 1)}
    assert set(zip(*np.nonzero(seen))) == expected
    assert coverage_ratio(g, seen) == pytest.approx(5 / 25)
    # Seeing the same cells again adds nothing to what was observed.
    again = camera_footprint(g, (0.5, 2.5), 0.0, 100.0, 2.0)
    assert np.count_nonzero(again & ~seen) == 0
    # Looking +y (yaw 90 deg) from the same spot sees the column above instead.
    seen = camera_footprint(g, (0.5, 2.5), math.pi / 2, 100.0, 2.0)
    assert set(zip(*np.nonzero(seen))) == {(2, 0), (3, 0), (4, 0), (3, 1)}


def test_camera_footprint_leaves_its_arguments_alone():
    occ = np.zeros((5, 5), bool)
    occ[2, 3] = True
    g = OccupancyGrid(occ, (0, 0), 1.0)
    position = np.array([0.5, 2.5])
    first = camera_footprint(g, position, 0.0, 100.0, 4.0)
    assert np.array_equal(g.occupied, occ) and position.tolist() == [0.5, 2.5]
    first[:] = False  # the caller owns the mask it got back
    assert np.array_equal(camera_footprint(g, position, 0.0, 100.0, 4.0),
                          camera_footprint(g, position, 0.0, 100.0, 4.0))
    assert camera_footprint(g, position, 0.0, 100.0, 4.0).any()


def test_camera_line_of_sight_blocked_by_a_wall_cell():
    occ = np.zeros((5, 5), bool)
    occ[2, 1] = True  # straight ahead of the camera
    g = OccupancyGrid(occ, (0, 0), 1.0)
    seen = camera_footprint(g, (0.5, 2.5), 0.0, 100.0, 2.0)
    # (2, 2) hides behind the wall; the diagonal cells are seen past its corners.
    assert set(zip(*np.nonzero(seen))) == {(2, 0), (1, 1), (3, 1)}
    assert coverage_ratio(g, seen) == pytest.approx(3 / 24)


def test_camera_looking_back_and_all_round():
    g = OccupancyGrid(np.zeros((1, 9), bool), (0, 0), 1.0)
    seen = camera_footprint(g, (4.5, 0.5), math.pi, 60.0, 10.0)  # looking -x from the middle
    assert seen[0].tolist() == [True] * 5 + [False] * 4
    seen = camera_footprint(g, (4.5, 0.5), 0.0, 360.0, 10.0)
    assert seen.all()


def test_camera_shadow_on_an_open_field_is_a_wedge():
    occ = np.zeros((21, 21), bool)
    occ[10, 12] = True
    g = OccupancyGrid(occ, (0, 0), 1.0)
    seen = camera_footprint(g, (10.5, 10.5), 0.0, 90.0, 10.0)
    # Cells straight behind the obstacle are hidden, cells off the shadow's wedge are seen.
    assert not seen[10, 13:].any()
    assert seen[10, 10:12].all()
    assert seen[14, 14] and seen[6, 14] and seen[10, 10]
    assert not seen[10, 9] and not seen[15, 10]  # behind the camera / outside the fov


def test_camera_footprint_and_coverage_validate():
    g = OccupancyGrid(np.zeros((3, 3), bool), (0, 0), 1.0)
    with pytest.raises(ValueError, match="bool"):
        coverage_ratio(g, np.zeros((3, 3), int))
    with pytest.raises(ValueError, match="outside"):
        camera_footprint(g, (5.0, 0.5), 0.0, 60.0, 5.0)
    with pytest.raises(ValueError, match="hfov_deg"):
        camera_footprint(g, (0.5, 0.5), 0.0, 0.0, 5.0)
    with pytest.raises(ValueError, match="range_m"):
        camera_footprint(g, (0.5, 0.5), 0.0, 60.0, -1.0)
