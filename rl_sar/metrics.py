"""Mission metrics of DESIGN.md ("Metric definitions"), as pure functions on numpy arrays.

- :class:`OccupancyGrid`: the 2-D grid that SPL's shortest path and the coverage ratio
  are measured on, with a rasteriser for circular and rectangular footprints.
- :func:`shortest_path_length`, :func:`path_length`, :func:`spl`: success weighted by
  path length (Anderson et al. 2018, "On Evaluation of Embodied Navigation Agents").
- :func:`observe_camera`, :func:`coverage_ratio`: the share of the arena's free cells
  that the forward camera has seen.
- :func:`time_to_rescue_stats`, :func:`rate`, :func:`latency_percentiles` and the
  summaries :func:`summarize_episodes` / :func:`summarize_llm` that turn per-episode
  records and LLM call logs into the ``metrics.json`` keys.

Nothing here imports the env, the DQN, the LLM layer or PyBullet.
"""

from __future__ import annotations

import heapq
import logging
import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Optional, Sequence

import cv2
import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "OccupancyGrid",
    "shortest_path_length",
    "path_length",
    "spl",
    "horizontal_fov_deg",
    "observe_camera",
    "coverage_ratio",
    "time_to_rescue_stats",
    "rate",
    "latency_percentiles",
    "OUTCOMES",
    "EpisodeRecord",
    "summarize_episodes",
    "summarize_llm",
]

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

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every cell's centre, two (ny, nx) arrays, m."""
        ny, nx = self.shape
        xs = self.origin[0] + (np.arange(nx) + 0.5) * self.resolution_m
        ys = self.origin[1] + (np.arange(ny) + 0.5) * self.resolution_m
        return np.meshgrid(xs, ys)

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


def path_length(positions) -> float:
    """Length of the polyline through ``positions`` (T, 2) or (T, 3), m; 0 for T < 2.

    Pass x-y columns only for SPL, which is measured on the 2-D grid.
    """
    pts = np.asarray(positions, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (T, 2) or (T, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("positions must be finite")
    if pts.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def spl(successes: Sequence[bool], shortest_lengths: Sequence[float], path_lengths: Sequence[float]) -> float:
    """Success weighted by path length: mean of S_i * l_i / max(p_i, l_i) (Anderson et al. 2018).

    ``l_i`` is the shortest free path start -> victim and ``p_i`` the path flown
    (which may end short of the victim: success is a detection, so p_i < l_i scores 1).
    Conventions where the formula is silent:
      - l_i = 0 (victim in the start cell): a success scores 1 (the 0/0 case included).
      - l_i = inf (no free path to the victim on the grid): the episode is left out of
        the mean, as Anderson et al. evaluate only episodes with a valid shortest path;
        if every episode is left out the result is nan.
    """
    s = np.asarray(successes, dtype=bool).reshape(-1)
    l = np.asarray(shortest_lengths, dtype=np.float64).reshape(-1)
    p = np.asarray(path_lengths, dtype=np.float64).reshape(-1)
    if not (s.size == l.size == p.size):
        raise ValueError(f"successes, shortest_lengths and path_lengths must have equal lengths, "
                         f"got {s.size}, {l.size}, {p.size}")
    if s.size == 0:
        raise ValueError("spl needs at least one episode, got 0")
    if np.any(np.isnan(l)) or np.any(l < 0):
        raise ValueError(f"shortest_lengths must be >= 0 (inf allowed), got {l.tolist()}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError(f"path_lengths must be finite and >= 0, got {p.tolist()}")
    valid = np.isfinite(l)
    if not np.all(valid):
        logger.info("spl: %d of %d episodes have no free path to the victim and are left out",
                    int((~valid).sum()), s.size)
    if not np.any(valid):
        return math.nan
    s, l, p = s[valid], l[valid], p[valid]
    denom = np.maximum(p, l)
    ratio = np.where(l == 0, 1.0, l / np.where(denom > 0, denom, 1.0))
    return float(np.mean(s * ratio))


def horizontal_fov_deg(vertical_fov_deg: float, width: int, height: int) -> float:
    """Horizontal field of view of a pinhole camera from its vertical one (PyBullet's fov), degrees."""
    if not 0 < vertical_fov_deg < 180:
        raise ValueError(f"vertical_fov_deg must lie in (0, 180), got {vertical_fov_deg}")
    if width <= 0 or height <= 0:
        raise ValueError(f"width and height must be > 0, got {width}x{height}")
    half = math.radians(vertical_fov_deg) / 2.0
    return math.degrees(2.0 * math.atan(math.tan(half) * width / height))


def _check_mask(grid: OccupancyGrid, observed_mask: np.ndarray) -> None:
    if not isinstance(observed_mask, np.ndarray) or observed_mask.dtype != bool:
        raise ValueError(f"observed_mask must be a bool numpy array, got "
                         f"{getattr(observed_mask, 'dtype', type(observed_mask).__name__)}")
    if observed_mask.shape != grid.shape:
        raise ValueError(f"observed_mask shape {observed_mask.shape} differs from the grid's {grid.shape}")


def observe_camera(grid: OccupancyGrid, observed_mask: np.ndarray, position_xy, yaw_rad: float,
                   hfov_deg: float, range_m: float) -> int:
    """Mark in ``observed_mask`` the free cells the forward camera sees now; returns how many were new.

    "Observed" is the camera's footprint on the 2-D grid: a free cell is observed when
    (a) its centre lies within ``range_m`` of the camera and within +-hfov/2 of the
    heading ``yaw_rad`` (x axis = 0, counter-clockwise), and (b) a camera ray reaches
    the cell before any occupied cell (line of sight). Rays are cast every
    resolution/2 of arc at ``range_m`` and sampled every resolution/4 along their
    length; the camera's own cell never blocks, and the world outside the grid
    does. Every occupied cell blocks, whatever the obstacle's height.
    """
    _check_mask(grid, observed_mask)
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
    cy, cx = cy[keep], cx[keep]
    new = int(np.count_nonzero(~observed_mask[cy, cx]))
    observed_mask[cy, cx] = True
    return new


def coverage_ratio(grid: OccupancyGrid, observed_mask: np.ndarray) -> float:
    """Observed free cells / free cells of ``grid`` (see :func:`observe_camera` for "observed")."""
    _check_mask(grid, observed_mask)
    n_free = grid.free_cells
    if n_free == 0:
        raise ValueError(f"the grid {grid.shape} has no free cell, so coverage is undefined")
    return float(np.count_nonzero(observed_mask & ~grid.occupied)) / n_free


def time_to_rescue_stats(times_s: Sequence[Optional[float]]) -> dict:
    """Mean and median time to rescue over the found victims, and the censored count.

    ``times_s`` holds one entry per episode: the simulated seconds to the first
    detection, or None when the victim was not found (censored). Returns
    ``{"mean": float|None, "median": float|None, "n_found": int, "n_censored": int}``;
    mean and median are None when nothing was found.
    """
    found = []
    for t in times_s:
        if t is None:
            continue
        t = float(t)
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"a time to rescue must be finite and >= 0 (None if not found), got {t}")
        found.append(t)
    n_censored = len(times_s) - len(found)
    if not found:
        return {"mean": None, "median": None, "n_found": 0, "n_censored": n_censored}
    arr = np.asarray(found)
    return {"mean": float(arr.mean()), "median": float(np.median(arr)),
            "n_found": len(found), "n_censored": n_censored}


def rate(flags: Iterable[bool]) -> Optional[float]:
    """Share of true flags (e.g. episodes with a collision / episodes); None when empty."""
    arr = np.asarray(list(flags), dtype=bool)
    if arr.size == 0:
        return None
    return float(np.count_nonzero(arr)) / arr.size


def latency_percentiles(latencies: Sequence[float], percentiles: Sequence[float] = (50, 95)) -> dict:
    """``{p: value}`` for each percentile p of ``latencies`` (numpy's linear interpolation), s.

    Every value is None when ``latencies`` is empty.
    """
    arr = np.asarray(list(latencies), dtype=np.float64)
    for q in percentiles:
        if not 0 <= q <= 100:
            raise ValueError(f"percentiles must lie in [0, 100], got {q}")
    if arr.size == 0:
        return {q: None for q in percentiles}
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"latencies must be finite and >= 0, got {arr.tolist()}")
    return {q: float(np.percentile(arr, q)) for q in percentiles}


OUTCOMES = ("success", "collision", "timeout", "abort", "exhausted")
"""How a mission episode can end: success (victim detected, no collision), collision,
timeout (step budget spent), abort (the LLM aborted), exhausted (the plan reached the
boundary without a detection)."""


@dataclass(frozen=True)
class EpisodeRecord:
    """What the metrics need from one evaluation episode."""

    outcome: str
    """How the episode ended, one of OUTCOMES."""
    time_to_rescue_s: Optional[float] = None
    """Simulated time from the start to the first detection, s; None unless outcome is success."""
    shortest_path_m: float = math.inf
    """Shortest free path start -> victim on the inflated grid (inf: unreachable), m."""
    path_length_m: float = 0.0
    """Length of the x-y path flown until the episode ended, m."""
    coverage_ratio: float = 0.0
    """Observed free cells / free cells at the episode's end, 1."""

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {self.outcome!r}")
        if (self.outcome == "success") != (self.time_to_rescue_s is not None):
            raise ValueError(f"time_to_rescue_s must be given exactly for a success, got outcome "
                             f"{self.outcome!r} with time_to_rescue_s={self.time_to_rescue_s}")
        if self.time_to_rescue_s is not None and not (math.isfinite(self.time_to_rescue_s)
                                                      and self.time_to_rescue_s >= 0):
            raise ValueError(f"time_to_rescue_s must be finite and >= 0, got {self.time_to_rescue_s}")
        if math.isnan(self.shortest_path_m) or self.shortest_path_m < 0:
            raise ValueError(f"shortest_path_m must be >= 0 (inf: unreachable), got {self.shortest_path_m}")
        if not (math.isfinite(self.path_length_m) and self.path_length_m >= 0):
            raise ValueError(f"path_length_m must be finite and >= 0, got {self.path_length_m}")
        if not 0.0 <= self.coverage_ratio <= 1.0:
            raise ValueError(f"coverage_ratio must lie in [0, 1], got {self.coverage_ratio}")

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    @classmethod
    def from_dict(cls, data: Mapping) -> "EpisodeRecord":
        """Build from a mapping (e.g. a line of episodes.jsonl); extra keys are ignored.

        A ``shortest_path_m`` of None stands for inf, since JSON has no infinity.
        """
        names = ("outcome", "time_to_rescue_s", "shortest_path_m", "path_length_m", "coverage_ratio")
        kwargs = {k: data[k] for k in names if k in data}
        if kwargs.get("shortest_path_m", 0.0) is None:
            kwargs["shortest_path_m"] = math.inf
        return cls(**kwargs)


def _json_float(x: Optional[float]) -> Optional[float]:
    """None for None or a non-finite float, so that json.dump writes valid JSON (no NaN)."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def summarize_episodes(records: Sequence[EpisodeRecord | Mapping]) -> dict:
    """The episode-level ``metrics.json`` keys from per-episode records (DESIGN.md definitions).

    Rates are over all episodes; time to rescue is over successes with the censored
    count beside it; SPL follows :func:`spl` (``spl_episodes`` says how many episodes
    had a reachable victim); ``coverage_ratio`` and ``path_length_m`` are means over
    episodes. Undefined values are None, never NaN.
    """
    recs = [r if isinstance(r, EpisodeRecord) else EpisodeRecord.from_dict(r) for r in records]
    if not recs:
        raise ValueError("summarize_episodes needs at least one episode record, got 0")
    outcomes = [r.outcome for r in recs]
    ttr = time_to_rescue_stats([r.time_to_rescue_s for r in recs])
    shortest = [r.shortest_path_m for r in recs]
    summary = {"episodes": len(recs)}
    for outcome in OUTCOMES:
        summary[f"{outcome}_rate"] = rate(o == outcome for o in outcomes)
    summary.update({
        "mean_time_to_rescue_s": ttr["mean"],
        "median_time_to_rescue_s": ttr["median"],
        "rescues_found": ttr["n_found"],
        "rescues_censored": ttr["n_censored"],
        "spl": _json_float(spl([r.success for r in recs], shortest, [r.path_length_m for r in recs])),
        "spl_episodes": int(sum(math.isfinite(l) for l in shortest)),
        "coverage_ratio": float(np.mean([r.coverage_ratio for r in recs])),
        "path_length_m": float(np.mean([r.path_length_m for r in recs])),
    })
    return summary


def summarize_llm(latencies_s: Sequence[float], n_outputs: int, n_rejected: int,
                  rejections_by_rule: Mapping[str, int], fallbacks: int) -> dict:
    """The LLM ``metrics.json`` keys: calls, latency p50/p95, hallucination rate and split, fallbacks.

    ``latencies_s`` has one entry per call (retries included in the call's time);
    ``n_outputs`` counts the model's answers and ``n_rejected`` those that failed
    validation before any repair, so the hallucination rate is n_rejected / n_outputs
    (None when there was no output). ``rejections_by_rule`` counts failures per rule;
    an output failing two rules counts under both.
    """
    if n_outputs < 0 or n_rejected < 0 or fallbacks < 0:
        raise ValueError(f"counts must be >= 0, got n_outputs={n_outputs}, n_rejected={n_rejected}, "
                         f"fallbacks={fallbacks}")
    if n_rejected > n_outputs:
        raise ValueError(f"n_rejected ({n_rejected}) exceeds n_outputs ({n_outputs})")
    for rule, count in rejections_by_rule.items():
        if count < 0:
            raise ValueError(f"rejection count for rule {rule!r} must be >= 0, got {count}")
    lat = latency_percentiles(latencies_s, (50, 95))
    return {
        "llm_calls": len(latencies_s),
        "llm_latency_p50_s": lat[50],
        "llm_latency_p95_s": lat[95],
        "hallucination_rate": (n_rejected / n_outputs) if n_outputs else None,
        "hallucinations_by_rule": {str(k): int(v) for k, v in sorted(rejections_by_rule.items())},
        "fallbacks": int(fallbacks),
    }
