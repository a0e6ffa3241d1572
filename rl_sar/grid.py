"""Geometry on the arena's 2-D occupancy grid: the map that SPL and coverage are measured on.

- :class:`OccupancyGrid`: a frozen bool grid over the x-y plane, built by rasterising circular
  and rectangular obstacle footprints, and grown by the drone's radius with :meth:`~OccupancyGrid.inflate`.
- :func:`shortest_path_length`: A* on the grid, the l_i of SPL (``rl_sar.metrics.spl``).
- :func:`camera_footprint`, :func:`coverage_ratio`: the free cells the camera sees from one pose,
  and the share of free cells seen over a mission (the mission's lookout accumulates the footprints).

Every function is pure: nothing here changes its arguments. Nothing here imports the env, the DQN,
the LLM layer or PyBullet; the evaluation builds the grid from ``World.circles`` and ``World.rects``.
"""

from __future__ import annotations

import heapq
import logging
import math
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import cv2
import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["OccupancyGrid", "shortest_path_length", "camera_footprint", "coverage_ratio"]

_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2-D occupancy grid over the world's x-y plane.

    Cell (iy, ix) covers x in [x0 + ix*res, x0 + (ix+1)*res) and y in
    [y0 + iy*res, y0 + (iy+1)*res): rows run along +y, columns along +x, and
    ``occupied[iy, ix]`` is indexed in that order. Everything outside the grid is
    treated as occupied (the arena's walls).
    """

    occupied: np.ndarray
    """Occupied cells, bool array of shape (ny, nx) indexed [iy, ix]."""
    origin: tuple[float, float]
    """World (x0, y0) of cell (0, 0)'s lower-left corner, m."""
    resolution_m: float
    """Side of one square cell, m."""

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] == 0 or occ.shape[1] == 0:
            raise ValueError(f"occupied must be a non-empty 2-D array (ny, nx), got shape {occ.shape}")
        if occ.dtype != bool:
            raise ValueError(f"occupied must be a bool array, got dtype {occ.dtype}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be a finite number > 0, got {self.resolution_m}")
        if len(self.origin) != 2:
            raise ValueError(f"origin must be (x0, y0), got {self.origin}")
        # A private read-only copy keeps the frozen grid frozen even if the caller's array changes.
        occ = occ.copy()
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @classmethod
    def empty(cls, bounds: tuple[float, float, float, float], resolution_m: float) -> "OccupancyGrid":
        """An all-free grid covering ``bounds`` = (x_min, x_max, y_min, y_max), m.

        The grid has ceil(extent / resolution) cells per axis, so it covers at least
        the bounds.
        """
        x_min, x_max, y_min, y_max = (float(b) for b in bounds)
        if not (x_max > x_min and y_max > y_min):
            raise ValueError(f"bounds must satisfy x_min < x_max and y_min < y_max, got {bounds}")
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"resolution_m must be a finite number > 0, got {resolution_m}")
        # The small tolerance keeps 100 m / 1 m from becoming 101 cells by rounding.
        nx = max(1, math.ceil((x_max - x_min) / resolution_m - 1e-9))
        ny = max(1, math.ceil((y_max - y_min) / resolution_m - 1e-9))
        return cls(np.zeros((ny, nx), dtype=bool), (x_min, y_min), resolution_m)

    @classmethod
    def from_shapes(cls, bounds: tuple[float, float, float, float], resolution_m: float,
                    circles: Iterable[Sequence[float]] = (),
                    rectangles: Iterable[Sequence[float]] = ()) -> "OccupancyGrid":
        """Rasterise obstacle footprints: a cell is occupied when a shape overlaps it.

        ``circles`` are (x, y, radius) and ``rectangles`` are (cx, cy, half_x, half_y,
        yaw_rad) in m and rad. Overlap is tested exactly (circle: distance from the
        centre to the cell's square; rectangle: separating axes), so a 0.2 m trunk
        still occupies the 1 m cell it stands in; touching edges do not count.
        """
        grid = cls.empty(bounds, resolution_m)
        occ = np.array(grid.occupied)
        res = grid.resolution_m
        x0, y0 = grid.origin
        ny, nx = occ.shape

        def window(x_lo, x_hi, y_lo, y_hi):
            ix0 = max(0, int(math.floor((x_lo - x0) / res)))
            ix1 = min(nx, int(math.floor((x_hi - x0) / res)) + 1)
            iy0 = max(0, int(math.floor((y_lo - y0) / res)))
            iy1 = min(ny, int(math.floor((y_hi - y0) / res)) + 1)
            return ix0, ix1, iy0, iy1

        for shape in circles:
            cx, cy, r = (float(s) for s in shape)
            if not r > 0:
                raise ValueError(f"circle radius must be > 0, got {shape}")
            ix0, ix1, iy0, iy1 = window(cx - r, cx + r, cy - r, cy + r)
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            lo_x = x0 + np.arange(ix0, ix1) * res
            lo_y = y0 + np.arange(iy0, iy1) * res
            dx = np.maximum(0.0, np.maximum(lo_x - cx, cx - (lo_x + res)))
            dy = np.maximum(0.0, np.maximum(lo_y - cy, cy - (lo_y + res)))
            occ[iy0:iy1, ix0:ix1] |= dy[:, None] ** 2 + dx[None, :] ** 2 < r * r

        for shape in rectangles:
            cx, cy, hx, hy, yaw = (float(s) for s in shape)
            if not (hx > 0 and hy > 0):
                raise ValueError(f"rectangle half sizes must be > 0, got {shape}")
            c, s = math.cos(yaw), math.sin(yaw)
            ex = abs(c) * hx + abs(s) * hy  # half extent of the rotated box along world x
            ey = abs(s) * hx + abs(c) * hy
            ix0, ix1, iy0, iy1 = window(cx - ex, cx + ex, cy - ey, cy + ey)
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            # Separating axis theorem for two convex polygons: the world axes are already
            # covered by the bounding window (strict overlap below), so only the box's own
            # axes remain. A cell's square projects onto a unit axis (a, b) as
            # centre +- res/2 * (|a| + |b|).
            ccx = x0 + (np.arange(ix0, ix1) + 0.5) * res
            ccy = y0 + (np.arange(iy0, iy1) + 0.5) * res
            rel_x = ccx[None, :] - cx
            rel_y = ccy[:, None] - cy
            half_cell = 0.5 * res * (abs(c) + abs(s))
            along_u = np.abs(rel_x * c + rel_y * s) < hx + half_cell
            along_v = np.abs(-rel_x * s + rel_y * c) < hy + half_cell
            in_x = np.abs(rel_x) < ex + 0.5 * res
            in_y = np.abs(rel_y) < ey + 0.5 * res
            occ[iy0:iy1, ix0:ix1] |= along_u & along_v & in_x & in_y
        return cls(occ, grid.origin, res)

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx), cells."""
        return self.occupied.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) covered by the grid, m."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution_m, y0, y0 + ny * self.resolution_m

    @property
    def free(self) -> np.ndarray:
        """Free cells, bool (ny, nx)."""
        return ~self.occupied

    @property
    def free_cells(self) -> int:
        """Number of free cells."""
        return int(self.occupied.size - np.count_nonzero(self.occupied))

    def world_to_cell(self, x, y):
        """(iy, ix) of the cell containing world point(s) (x, y); ints or int arrays.

        Points outside the grid give indices outside [0, ny) x [0, nx); see
        :meth:`in_bounds`.
        """
        ix = np.floor((np.asarray(x, dtype=np.float64) - self.origin[0]) / self.resolution_m).astype(np.int64)
        iy = np.floor((np.asarray(y, dtype=np.float64) - self.origin[1]) / self.resolution_m).astype(np.int64)
        if ix.ndim == 0:
            return int(iy), int(ix)
        return iy, ix

    def in_bounds(self, iy, ix):
        """Whether cell index (iy, ix) lies inside the grid (bool or bool array)."""
        ny, nx = self.shape
        return (np.asarray(iy) >= 0) & (np.asarray(iy) < ny) & (np.asarray(ix) >= 0) & (np.asarray(ix) < nx)

    def cell_center(self, iy, ix):
        """World (x, y) of the centre of cell (iy, ix), m."""
        return (self.origin[0] + (np.asarray(ix) + 0.5) * self.resolution_m,
                self.origin[1] + (np.asarray(iy) + 0.5) * self.resolution_m)

    def inflate(self, radius_m: float) -> "OccupancyGrid":
        """A new grid whose obstacles are grown by ``radius_m`` (the drone's radius).

        A free cell becomes occupied when its centre lies closer than ``radius_m`` to
        an occupied cell's square, i.e. when a disk of that radius centred there would
        overlap the obstacle: the grid then holds the drone centre's free space.
        """
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise ValueError(f"radius_m must be a finite number >= 0, got {radius_m}")
        res = self.resolution_m
        reach = int(math.ceil(radius_m / res + 0.5))
        out = np.array(self.occupied)
        ny, nx = self.shape
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                if dx == 0 and dy == 0:
                    continue
                gap_x = max(0.0, (abs(dx) - 0.5) * res)
                gap_y = max(0.0, (abs(dy) - 0.5) * res)
                if gap_x * gap_x + gap_y * gap_y >= radius_m * radius_m:
                    continue
                # Cell (iy, ix) is occupied if cell (iy + dy, ix + dx) was.
                src = self.occupied[max(0, dy):ny + min(0, dy), max(0, dx):nx + min(0, dx)]
                out[max(0, -dy):ny + min(0, -dy), max(0, -dx):nx + min(0, -dx)] |= src
        return OccupancyGrid(out, self.origin, res)


def _cell_of(grid: OccupancyGrid, xy, name: str) -> tuple[int, int]:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1)
    if xy.shape[0] < 2 or not np.all(np.isfinite(xy[:2])):
        raise ValueError(f"{name} must be a finite (x, y), got {xy}")
    iy, ix = grid.world_to_cell(xy[0], xy[1])
    if not grid.in_bounds(iy, ix):
        raise ValueError(f"{name} {tuple(xy[:2])} lies outside the grid bounds {grid.bounds}")
    return iy, ix


def _nearest_free(grid: OccupancyGrid, iy: int, ix: int) -> Optional[tuple[int, int]]:
    """The free cell whose centre is nearest to cell (iy, ix)'s; None if none is free."""
    if not grid.occupied[iy, ix]:
        return iy, ix
    fy, fx = np.nonzero(~grid.occupied)
    if fy.size == 0:
        return None
    k = int(np.argmin((fy - iy) ** 2 + (fx - ix) ** 2))
    return int(fy[k]), int(fx[k])


def shortest_path_length(grid: OccupancyGrid, start_xy, goal_xy) -> float:
    """Length of the shortest 8-connected path from the start's cell to the goal's cell, m.

    A* with the octile heuristic on ``grid`` (inflate it first for the drone's radius).
    Orthogonal steps cost one resolution, diagonal steps sqrt(2) resolutions, and a
    diagonal step is allowed only when both orthogonal cells beside it are free (no
    cutting an obstacle's corner). A start or goal inside an occupied cell is snapped
    to the nearest free cell (by centre distance), since the rasterised or inflated
    obstacle may cover a point that is free in the world. Returns ``math.inf`` when
    the goal cannot be reached. Raises ``ValueError`` for a point outside the grid.
    """
    s_cell = _cell_of(grid, start_xy, "start_xy")
    g_cell = _cell_of(grid, goal_xy, "goal_xy")
    s_free = _nearest_free(grid, *s_cell)
    g_free = _nearest_free(grid, *g_cell)
    if s_free is None or g_free is None:
        return math.inf
    if s_free != s_cell or g_free != g_cell:
        logger.debug("snapped start %s -> %s, goal %s -> %s to free cells", s_cell, s_free, g_cell, g_free)
    if s_free == g_free:
        return 0.0
    # Without corner cutting every diagonal step can be replaced by two free orthogonal
    # ones, so reachability is 4-connectivity: one labelling pass answers the
    # unreachable case, which would otherwise make A* exhaust the start's whole region.
    _, labels = cv2.connectedComponents((~grid.occupied).astype(np.uint8), connectivity=4)
    if labels[s_free] != labels[g_free]:
        return math.inf
    ny, nx = grid.shape
    width = nx + 2
    # Pad with an occupied border so that neighbour offsets never need a bounds check.
    padded = np.ones((ny + 2, width), dtype=bool)
    padded[1:-1, 1:-1] = grid.occupied
    free = (~padded).ravel().tolist()
    start = (s_free[0] + 1) * width + s_free[1] + 1
    goal = (g_free[0] + 1) * width + g_free[1] + 1
    gy, gx = divmod(goal, width)
    n = len(free)
    dist = [math.inf] * n
    closed = bytearray(n)
    dist[start] = 0.0
    orth = (1, -1, width, -width)
    # Each diagonal with the two orthogonal cells it would squeeze between.
    diag = ((width + 1, width, 1), (width - 1, width, -1), (-width + 1, -width, 1), (-width - 1, -width, -1))
    k = _SQRT2 - 2.0

    def heuristic(i: int) -> float:
        # Octile distance max + (sqrt2 - 1) * min, written as dx + dy + (sqrt2 - 2) * min.
        iy, ix = divmod(i, width)
        dy, dx = abs(iy - gy), abs(ix - gx)
        return dx + dy + k * (dx if dx < dy else dy)

    heap = [(heuristic(start), 0.0, start)]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, d, i = pop(heap)
        if closed[i]:
            continue
        if i == goal:
            return d * grid.resolution_m
        closed[i] = 1
        for off in orth:
            j = i + off
            if free[j] and not closed[j]:
                nd = d + 1.0
                if nd < dist[j]:
                    dist[j] = nd
                    push(heap, (nd + heuristic(j), nd, j))
        for off, side_a, side_b in diag:
            j = i + off
            if free[j] and free[i + side_a] and free[i + side_b] and not closed[j]:
                nd = d + _SQRT2
                if nd < dist[j]:
                    dist[j] = nd
                    push(heap, (nd + heuristic(j), nd, j))
    return math.inf


def _check_mask(grid: OccupancyGrid, observed_mask: np.ndarray) -> None:
    if not isinstance(observed_mask, np.ndarray) or observed_mask.dtype != bool:
        raise ValueError(f"observed_mask must be a bool numpy array, got "
                         f"{getattr(observed_mask, 'dtype', type(observed_mask).__name__)}")
    if observed_mask.shape != grid.shape:
        raise ValueError(f"observed_mask shape {observed_mask.shape} differs from the grid's {grid.shape}")


def camera_footprint(grid: OccupancyGrid, position_xy, yaw_rad: float, hfov_deg: float,
                     range_m: float) -> np.ndarray:
    """The free cells the forward camera sees from one pose, a bool (ny, nx) mask.

    "Seen" is the camera's footprint on the 2-D grid: a free cell is seen when
    (a) its centre lies within ``range_m`` of the camera and within +-hfov/2 of the
    heading ``yaw_rad`` (x axis = 0, counter-clockwise), and (b) a camera ray reaches
    the cell before any occupied cell (line of sight). Rays are cast every
    resolution/2 of arc at ``range_m`` and sampled every resolution/4 along their
    length; the camera's own cell never blocks, and the world outside the grid
    does. Every occupied cell blocks, whatever the obstacle's height.
    """
    if not 0 < hfov_deg <= 360:
        raise ValueError(f"hfov_deg must lie in (0, 360], got {hfov_deg}")
    if not (math.isfinite(range_m) and range_m > 0):
        raise ValueError(f"range_m must be a finite number > 0, got {range_m}")
    px, py = (float(c) for c in np.asarray(position_xy, dtype=np.float64).reshape(-1)[:2])
    own_iy, own_ix = _cell_of(grid, (px, py), "position_xy")
    res = grid.resolution_m
    ny, nx = grid.shape
    half = math.radians(hfov_deg) / 2.0

    n_rays = max(2, int(math.ceil(2.0 * half * range_m / (0.5 * res))) + 1)
    step = 0.25 * res
    radii = np.arange(1, int(math.ceil(range_m / step)) + 1) * step
    radii[-1] = min(radii[-1], range_m)
    angles = yaw_rad + np.linspace(-half, half, n_rays)
    xs = px + np.cos(angles)[:, None] * radii[None, :]
    ys = py + np.sin(angles)[:, None] * radii[None, :]
    ix = np.floor((xs - grid.origin[0]) / res).astype(np.int64)
    iy = np.floor((ys - grid.origin[1]) / res).astype(np.int64)
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    ixc = np.clip(ix, 0, nx - 1)
    iyc = np.clip(iy, 0, ny - 1)
    blocking = ~inside | grid.occupied[iyc, ixc]
    blocking &= ~((iyc == own_iy) & (ixc == own_ix) & inside)
    # A sample is seen when no sample up to and including it along its ray is blocking.
    seen = ~np.logical_or.accumulate(blocking, axis=1)
    seen_cells = np.unique(np.append(iyc[seen] * nx + ixc[seen], own_iy * nx + own_ix))
    cy, cx = np.divmod(seen_cells, nx)
    ccx, ccy = grid.cell_center(cy, cx)
    dx, dy = ccx - px, ccy - py
    off_axis = np.abs(np.angle(np.exp(1j * (np.arctan2(dy, dx) - yaw_rad))))
    # A tiny tolerance keeps cells whose centre sits exactly on the sector's edge.
    in_sector = (dx * dx + dy * dy <= range_m * range_m + 1e-9) & (
        (off_axis <= half + 1e-9) | ((dx == 0) & (dy == 0)))
    cy, cx = cy[in_sector], cx[in_sector]
    keep = ~grid.occupied[cy, cx]
    footprint = np.zeros(grid.shape, dtype=bool)
    footprint[cy[keep], cx[keep]] = True
    return footprint


def coverage_ratio(grid: OccupancyGrid, observed_mask: np.ndarray) -> float:
    """Observed free cells / free cells of ``grid`` ("observed": in some :func:`camera_footprint`)."""
    _check_mask(grid, observed_mask)
    n_free = grid.free_cells
    if n_free == 0:
        raise ValueError(f"the grid {grid.shape} has no free cell, so coverage is undefined")
    return float(np.count_nonzero(observed_mask & ~grid.occupied)) / n_free
