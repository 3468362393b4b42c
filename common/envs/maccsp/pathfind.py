"""Is there a pilot corridor? A flood fill on a coarse occupancy grid, with certificates to skip most searches.

Definition (the env's `path_open`): the map is cut into square cells of `grid_cell_km`. A cell is *free*
iff its centre is farther than R_now_j + path_margin_km from every radar j. The path is open iff a
4-connected chain of free cells joins the cell holding the pilot's start to a cell whose centre is within
`strike_radius_km` of the target. With margin >= cell / 2 the polyline through the chain's cell centres
stays outside every current detection disc (a 1-cell step between two centres, each > R + cell/2 from a
radar, never comes within R of it), so the chain is a real undetected route.

A search (occupancy grid + connected-component labelling) costs ~0.1-0.2 ms and the env asks every step, so
each answer comes with a certificate that stays valid while radii move the right way: "blocked" holds
while every radar that covers a cell on the border of the pilot's reachable region stays at least as
large as it needs to be to keep covering that cell; "open" holds while every radar stays smaller than its
distance to one found chain. Only when the certificate breaks is the grid searched again, and a blocked
answer is first sought at radii shrunk by `slack_km`, so that its certificate has room to spare while
jamming shrinks the discs step by step (the slack halves each time that first search finds the path open,
and is restored once it succeeds again).
"""

from __future__ import annotations

import math

import numpy as np

try:  # optional fast path: connected-component labelling in C
    from scipy.ndimage import label as _label
except ImportError:  # pragma: no cover - scipy is installed with mpe2
    _label = None
_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)  # 4-connectivity, passed so label skips building it


class PathTester:
    """Grid geometry for one map; `reset(radar_xy)` per episode, then `is_open(r_now)` per step."""

    def __init__(self, width_km: float, height_km: float, cell_km: float, margin_km: float,
                 start_xy: tuple[float, float], goal_xy: tuple[float, float], goal_radius_km: float,
                 slack_km: float = 1.0) -> None:
        self.cell = float(cell_km)
        self.margin = float(margin_km)
        self.nx = max(1, math.ceil(width_km / cell_km))
        self.ny = max(1, math.ceil(height_km / cell_km))
        self.x0, self.y0 = -0.5 * width_km, -0.5 * height_km
        xs = self.x0 + (np.arange(self.nx) + 0.5) * cell_km
        ys = self.y0 + (np.arange(self.ny) + 0.5) * cell_km
        self.cx, self.cy = np.meshgrid(xs, ys)  # (ny, nx) cell centres
        self.start = self.cell_of(start_xy)
        self.goal = (self.cx - goal_xy[0]) ** 2 + (self.cy - goal_xy[1]) ** 2 <= goal_radius_km**2
        if not self.goal.any():  # a goal radius under half a cell: the cell holding the target
            self.goal[self.cell_of(goal_xy)] = True
        self.dist: np.ndarray = np.zeros((0, self.ny, self.nx))
        self.slack = float(slack_km)
        self._slack_now = self.slack
        self._cert_block: np.ndarray | None = None
        self._cert_open: np.ndarray | None = None
        self._open_free: np.ndarray | None = None
        self.searches = 0  # grid searches since construction (the bench and tests read it)

    def cell_of(self, xy: tuple[float, float] | np.ndarray) -> tuple[int, int]:
        col = int(np.clip((xy[0] - self.x0) // self.cell, 0, self.nx - 1))
        row = int(np.clip((xy[1] - self.y0) // self.cell, 0, self.ny - 1))
        return row, col

    def reset(self, radar_xy: np.ndarray) -> None:
        """New radar positions: distances from every radar to every cell centre, certificates dropped."""
        rx = np.asarray(radar_xy, np.float64)[:, 0, None, None]
        ry = np.asarray(radar_xy, np.float64)[:, 1, None, None]
        self.dist = np.sqrt((self.cx[None] - rx) ** 2 + (self.cy[None] - ry) ** 2)  # (m, ny, nx)
        self._cert_block = self._cert_open = self._open_free = None
        self._slack_now = self.slack

    def free(self, r_now: np.ndarray) -> np.ndarray:
        """(ny, nx) bool occupancy: True where no radar's disc (plus margin) covers the cell centre."""
        return (self.dist > (np.asarray(r_now) + self.margin)[:, None, None]).all(axis=0)

    def is_open(self, r_now: np.ndarray) -> bool:
        """The path test at these radii; searches only when the last certificate does not decide it."""
        r = np.asarray(r_now, np.float64)
        if self._cert_block is not None and not np.count_nonzero(r < self._cert_block):
            return False
        if self._open_free is not None:  # last answer was open: build its certificate now, once
            self._cert_open = self._open_certificate(self._open_free)
            self._open_free = None
        if self._cert_open is not None and not np.count_nonzero(r >= self._cert_open):
            return True
        return self._search(r)

    def _search(self, r: np.ndarray) -> bool:
        """Search at r - slack first: blocked there means blocked here too (smaller discs, more free cells),
        and the certificate from that search survives until some radar shrinks by about the slack."""
        self._cert_block = self._cert_open = self._open_free = None
        if self._slack_now >= 0.1 * self.slack > 0.0:
            r_lo = np.maximum(r - self._slack_now, 0.0)
            self.searches += 1
            reach = start_component(self.free(r_lo), self.start)
            if not np.count_nonzero(reach & self.goal):
                self._cert_block = self._blocked_certificate(reach, r_lo)
                self._slack_now = self.slack
                return False
            self._slack_now *= 0.5  # close to opening: try less slack next time, then none
        self.searches += 1
        free = self.free(r)
        reach = start_component(free, self.start)
        if not np.count_nonzero(reach & self.goal):
            self._cert_block = self._blocked_certificate(reach, r)
            return False
        self._open_free = free  # the open certificate (a BFS for one corridor) is built only if asked for
        return True

    def _open_certificate(self, free: np.ndarray) -> np.ndarray:
        """Per radar, the radius it must stay below so one open corridor's cells stay free."""
        _, layer, hit = flood(free, self.start, self.goal)
        assert hit is not None
        cells = backtrack(layer, hit)
        return self.dist[:, cells[:, 0], cells[:, 1]].min(axis=1) - self.margin

    def _blocked_certificate(self, reach: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Per radar, the radius it must keep so the cells walling in `reach` stay covered (-inf: any)."""
        if reach.any():
            border = dilate(reach) & ~reach
        else:  # the start cell itself is covered
            border = np.zeros_like(reach)
            border[self.start] = True
        d = self.dist[:, border]  # (m, k)
        slack = (r[:, None] + self.margin) - d
        owner = np.argmax(slack, axis=0)  # the radar with most room covers each border cell
        need = d[owner, np.arange(d.shape[1])] - self.margin
        cert = np.full(r.shape, -np.inf)
        np.maximum.at(cert, owner, need)
        return cert

    def corridor(self, r_now: np.ndarray) -> np.ndarray | None:
        """(k, 2) km polyline of cell centres of one open corridor at these radii, or None if blocked."""
        free = self.free(np.asarray(r_now, np.float64))
        _, layer, hit = flood(free, self.start, self.goal)
        if hit is None:
            return None
        cells = backtrack(layer, hit)
        return np.stack([self.cx[cells[:, 0], cells[:, 1]], self.cy[cells[:, 0], cells[:, 1]]], axis=1)


def start_component(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Bool mask of the 4-connected free cells joined to `start` (empty if the start cell is covered).

    Uses scipy.ndimage.label (C, ~30 us on the default grid; scipy comes with mpe2) and falls back to the
    numpy flood otherwise.
    """
    if not free[start]:
        return np.zeros_like(free)
    if _label is None:
        return flood(free, start, np.zeros_like(free))[0]
    labels, _ = _label(free, _CROSS)
    return labels == labels[start]


def dilate(mask: np.ndarray) -> np.ndarray:
    """4-neighbourhood dilation of a 2-D bool mask (the mask itself included)."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def flood(free: np.ndarray, start: tuple[int, int], goal: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """Breadth-first flood over free cells from `start`, one 4-neighbour layer per numpy pass.

    Returns (reach, layer, hit): cells reached (complete when no goal was hit), the BFS layer of each
    reached cell (-1 elsewhere), and a goal cell reached first (None if the goal is cut off).
    """
    reach = np.zeros_like(free)
    layer = np.full(free.shape, -1, np.int32)
    if not free[start]:
        return reach, layer, None
    reach[start] = True
    layer[start] = 0
    if goal[start]:
        return reach, layer, start
    front = reach.copy()
    k = 0
    while True:
        k += 1
        grow = dilate(front)
        grow &= free
        grow &= ~reach
        if not grow.any():
            return reach, layer, None
        reach |= grow
        layer[grow] = k
        hits = grow & goal
        if hits.any():
            row, col = np.argwhere(hits)[0]
            return reach, layer, (int(row), int(col))
        front = grow


def backtrack(layer: np.ndarray, end: tuple[int, int]) -> np.ndarray:
    """(k, 2) int cells from the start (layer 0) to `end`, stepping down one BFS layer at a time."""
    ny, nx = layer.shape
    row, col = end
    cells = [(row, col)]
    while layer[row, col] > 0:
        want = layer[row, col] - 1
        for dr, dc in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            r2, c2 = row + dr, col + dc
            if 0 <= r2 < ny and 0 <= c2 < nx and layer[r2, c2] == want:
                row, col = r2, c2
                break
        cells.append((row, col))
    return np.array(cells[::-1], np.int64)
