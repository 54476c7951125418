"""Suggestive paths (the paper's 3.1.2): A* on the free-space grid for an end effector from its
start to the goal with a clearance from obstacles, and a 2D root path on the walkable map; both
shortcut (line of sight), corner-cut (Chaikin) and resampled to the motion's frame count.

A* (Hart, Nilsson, Raphael 1968) runs on a compact heapq implementation over flat numpy indices:
26-connected in 3D / 8-connected in 2D, step costs 1, sqrt 2, sqrt 3 voxels, and the octile
distance as heuristic (the exact obstacle-free cost on such a lattice, so admissible and
consistent, and the search expands little more than the path in open rooms). The 3D search runs
on the SDF grid subsampled to `path_voxel_m` (8 cm by default); a node is free when its SDF is at
least the clearance. Start and goal may lie within `attach_radius_m` of free space (a hand goal
sits on a surface) and are joined to the nearest free node *in sight* of them, in a component
both reach: the straight segment to it keeps the grid's SDF >= -goal_tolerance and crosses no
triangle of the mesh, except, for a point in an obstacle's material, within the goal tolerance
(it may leave the obstacle it is in); a point that sees no free node that way (wedged between
surfaces) may see through them within the goal tolerance. The mesh test sees doors and walls
thinner than the grid resolves: the nearest free node of a goal on a closed door's outside can
lie behind the door, and the nearest of one inside a closed box can lie outside it. Connected
components of free space are labelled once per clearance, so an enclosed goal is refused
without a search.

Open floor (a scene without a room shell): start, goal and paths may lie beyond the SDF grid,
within `open_floor_extent_m`; the 3D lattice and the walkable map are then padded with the SDF
(or capsule clearance) that `SdfGrid.sample` extends there, to cover them plus
`OPEN_FLOOR_MARGIN_M`.
"""

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from models.scene.bps import resample_polyline
from models.scene.config import SceneConfig
from models.scene.errors import InvalidStart, Unreachable
from models.scene.grid import SdfGrid
from models.scene.surfaces import Surfaces
from models.scene.walkable import Floor, WalkableMap


@dataclass
class SuggestivePath:
    points: np.ndarray  # [n_frames, 3] float32, meters
    waypoints: np.ndarray  # [m, 3] the shortcut polyline before resampling
    length_m: float
    min_clearance_m: float  # smallest SDF (3D) or capsule clearance (2D) along the path
    expanded: int  # A* node expansions
    seconds: float
    info: dict = field(default_factory=dict)


def astar(free: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]) -> tuple[list, int]:
    """Shortest 8/26-connected path over True cells of a 2D/3D boolean array.

    Returns (list of index tuples from start to goal, or [] if none; number of expansions).
    """
    nd = free.ndim
    padded = np.pad(free, 1, constant_values=False)
    shape = padded.shape
    strides = [int(np.prod(shape[d + 1 :])) for d in range(nd)]
    grid = padded.reshape(-1).tobytes()
    steps = [s for s in np.ndindex(*(3,) * nd) if any(v != 1 for v in s)]
    moves = [
        (
            sum((v - 1) * st for v, st in zip(s, strides, strict=True)),
            math.sqrt(sum((v - 1) ** 2 for v in s)),
        )
        for s in steps
    ]

    def flat(idx: tuple[int, ...]) -> int:
        return sum((i + 1) * st for i, st in zip(idx, strides, strict=True))

    s, g = flat(start), flat(goal)
    if not (grid[s] and grid[g]):
        return [], 0
    gcoord = [goal[d] + 1 for d in range(nd)]
    c2, c3 = math.sqrt(2) - 1, math.sqrt(3) - math.sqrt(2)

    def heuristic(node: int) -> float:
        rest, dist = node, []
        for st in strides:
            q, rest = divmod(rest, st)
            dist.append(abs(q - gcoord[len(dist)]))
        dist.sort()
        if nd == 2:
            return dist[1] + c2 * dist[0]
        return dist[2] + c2 * dist[1] + c3 * dist[0]

    best = {s: 0.0}
    parent = {s: -1}
    heap = [(heuristic(s), 0.0, s)]
    closed = set()
    expanded = 0
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node == g:
            break
        closed.add(node)
        expanded += 1
        for off, step in moves:
            nb = node + off
            if not grid[nb] or nb in closed:
                continue
            new = cost + step
            if new < best.get(nb, math.inf):
                best[nb] = new
                parent[nb] = node
                heapq.heappush(heap, (new + heuristic(nb), new, nb))
    if g not in parent:
        return [], expanded
    out, node = [], g
    while node != -1:
        rest, idx = node, []
        for st in strides:
            q, rest = divmod(rest, st)
            idx.append(q - 1)
        out.append(tuple(idx))
        node = parent[node]
    return out[::-1], expanded


_SIGHT_EPS_M = 1e-3  # slack of the sight-line test (float16 grid values, trilinear lookups)
_SIGHT_BATCH = 48  # attach candidates tested per batch, nearest first
_SIGHT_SKIP_M = 2e-3  # a sight line is tested against the mesh from this far off its endpoint

OPEN_FLOOR_MARGIN_M = 1.0
"""Beyond the grid (open floor), the planners' lattices are padded to cover the start and the
goal plus this much: room for a standing spot within reach of the goal and a detour."""


class _Nodes:
    """The 3D A* lattice: the SDF at nodes `node_voxel` apart, node (i, j, k) at `origin +
    node_voxel * ((i, j, k) - offset)`, with its free-space components per clearance."""

    def __init__(self, values: np.ndarray, offset: tuple[int, int, int]) -> None:
        self.values, self.offset = values, np.asarray(offset)
        self._labels: dict[float, np.ndarray] = {}

    def free(self, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        if clearance not in self._labels:
            free = self.values >= clearance
            self._labels[clearance] = ndimage.label(free, structure=np.ones((3, 3, 3)))[0]
        labels = self._labels[clearance]
        return labels > 0, labels


class PathPlanner:
    """End-effector (3D) and root (2D) suggestive paths in one scene."""

    def __init__(
        self, grid: SdfGrid, floor: Floor, config: SceneConfig, surfaces: Surfaces | None = None
    ) -> None:
        self.grid, self.floor, self.config = grid, floor, config
        self.surfaces = surfaces  # the mesh, for sight lines (None: the grid alone)
        self.stride = max(1, round(config.path_voxel_m / grid.spec.voxel))
        self.node_voxel = self.stride * grid.spec.voxel
        values = np.asarray(
            grid.values[:: self.stride, :: self.stride, :: self.stride], dtype=np.float32
        )
        of = grid.open_floor
        if of is not None:  # the node values are `grid.sample`'s, open-floor bound included
            x, y, z = (
                grid.spec.origin[d] + self.node_voxel * np.arange(values.shape[d]) for d in range(3)
            )
            off = of.off_mesh(x[:, None], z[None])[:, None, :]
            values = np.where(off, np.minimum(values, (y - of.y)[None, :, None]), values)
            values = values.astype(np.float32)
        self._nodes = _Nodes(values, (0, 0, 0))
        self._padded: tuple[tuple, _Nodes] | None = None  # the last padded lattice

    @property
    def extent(self) -> float:
        """How far (m, horizontally) the scene reaches beyond the grid: the open floor's."""
        return self.config.open_floor_extent_m if self.grid.open_floor is not None else 0.0

    def in_scene(self, p: np.ndarray) -> bool:
        """Within the grid, or (open floor) within the grid's height and the open floor's
        extent beyond it."""
        spec = self.grid.spec
        if spec.contains(p):
            return True
        lo, hi = np.asarray(spec.origin), spec.upper
        if not (lo[1] - 1e-9 <= p[1] <= hi[1] + 1e-9):
            return False
        d = np.maximum(np.maximum(lo - p, p - hi), 0.0)[[0, 2]]
        return bool(np.hypot(*d) <= self.extent + 1e-9)

    # ------------------------------------------------------------------ 3D
    def _free(self, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        return self._nodes.free(clearance)

    def _lattice(self, points: np.ndarray) -> _Nodes:
        """The grid's node lattice, padded with open-floor nodes (the SDF sampled there, which
        extends the grid as `SdfGrid.sample` does) if `points` plus the margin leave it."""
        base = self._nodes
        if self.grid.open_floor is None:
            return base
        nv, origin = self.node_voxel, np.asarray(self.grid.spec.origin)
        n = np.asarray(base.values.shape)
        u = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - origin) / nv
        m = (OPEN_FLOOR_MARGIN_M + self.config.attach_radius_m) / nv
        lim = self.extent / nv
        need_lo = np.clip(np.ceil(m - u.min(0)), 0, np.ceil(lim)).astype(np.int64)
        need_hi = np.clip(np.ceil(u.max(0) + m - (n - 1)), 0, np.ceil(lim)).astype(np.int64)
        need_lo[1] = need_hi[1] = 0  # the open floor is padded horizontally only
        if not (need_lo.any() or need_hi.any()):
            return base
        key = (tuple(need_lo), tuple(need_hi))
        if self._padded is not None and self._padded[0] == key:
            return self._padded[1]
        shape = n + need_lo + need_hi
        x0, z0 = int(need_lo[0]), int(need_lo[2])
        values = np.empty(tuple(shape), dtype=np.float32)
        values[x0 : x0 + n[0], :, z0 : z0 + n[2]] = base.values
        pad = np.ones((shape[0], shape[2]), dtype=bool)
        pad[x0 : x0 + n[0], z0 : z0 + n[2]] = False
        ip, kp = np.nonzero(pad)
        x, z = origin[0] + nv * (ip - x0), origin[2] + nv * (kp - z0)
        values[ip, :, kp] = self._open_columns(x, z, origin[1] + nv * np.arange(shape[1]))
        nodes = _Nodes(values, (int(x0), 0, int(z0)))
        self._padded = (key, nodes)
        return nodes

    def _open_columns(self, x: np.ndarray, z: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """`grid.sample` at the points (x[c], ys[j], z[c]) [C, J] with ys within the grid's
        height: the stored field at the nearest point c of the grid box (one trilinear lookup
        per distinct c, i.e. per column of the box's border) plus the distance to it, at most
        the height above the open floor off the mesh."""
        spec, of = self.grid.spec, self.grid.open_floor
        lo, hi = np.asarray(spec.origin), spec.upper
        cx, cz = np.clip(x, lo[0], hi[0]), np.clip(z, lo[2], hi[2])
        cols, inv = np.unique(np.stack([cx, cz], 1), axis=0, return_inverse=True)
        pts = np.empty((len(cols), len(ys), 3))
        pts[..., 0], pts[..., 1], pts[..., 2] = cols[:, :1], ys[None], cols[:, 1:]
        raw = SdfGrid(self.grid.values, spec).sample(pts)[inv.reshape(-1)]  # [C, J]
        d = np.hypot(x - cx, z - cz)[:, None]
        out = raw + np.where(raw >= 0, 1.0, -1.0) * d
        if of is not None:
            plane = (ys - of.y)[None]
            out = np.where(of.off_mesh(x, z)[:, None], np.minimum(out, plane), out)
        return out.astype(np.float32)

    def _node_pos(self, idx: np.ndarray, nodes: _Nodes | None = None) -> np.ndarray:
        offset = 0 if nodes is None else nodes.offset
        return np.asarray(self.grid.spec.origin) + self.node_voxel * (np.asarray(idx) - offset)

    def _slack(self, p: np.ndarray) -> float:
        """How far from an endpoint (start or goal) its sight lines may cross surfaces: the
        goal tolerance if it lies in an obstacle's material (so it may leave that obstacle,
        either way), else 0 (it may not cross any surface, however thin). In material: by the
        mesh's parts (`Surfaces.in_material`) within the goal tolerance of the mesh, which
        sees walls and doors too thin for the grid; by the grid's sign without a mesh."""
        tol = self.config.goal_tolerance_m
        if self.surfaces is None:
            return tol if float(self.grid.sample(p[None])[0]) < 0 else 0.0
        if self.surfaces.squared_distance(p[None])[0] > tol**2:
            return 0.0
        return tol if bool(self.surfaces.in_material(p[None])[0]) else 0.0

    def _mesh_clear(self, a: np.ndarray, b: np.ndarray, trim_a=0.0, trim_b=0.0) -> np.ndarray:
        """Whether segments a -> b cross none of the mesh's triangles (always True without a
        mesh), testing from `trim_a` after a to `trim_b` before b (an endpoint's slack, see
        `_slack`, plus `_SIGHT_SKIP_M` for the surface it touches)."""
        a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
        if self.surfaces is None or len(a) == 0:
            return np.ones(len(a), dtype=bool)
        trim_a, trim_b = (
            np.broadcast_to(np.asarray(t, np.float64), (len(a),))[:, None] for t in (trim_a, trim_b)
        )
        length = np.linalg.norm(b - a, axis=1, keepdims=True)
        u = (b - a) / np.maximum(length, 1e-12)
        short = (length <= trim_a + trim_b)[:, 0]
        return short | self.surfaces.segments_clear(a + u * trim_a, b - u * trim_b)

    def _attach(
        self, p: np.ndarray, free: np.ndarray, labels: np.ndarray, nodes: _Nodes
    ) -> tuple[dict[int, tuple[tuple[int, ...], float]], float]:
        """The components p may join (see `_attach_options`) and the slack used: its own (see
        `_slack`), or, if it sees no free node at all that way (wedged between surfaces), the
        goal tolerance: then it joins whatever lies within the tolerance beyond them."""
        slack = self._slack(p)
        options = self._attach_options(p, free, labels, nodes, slack)
        if not options and slack < self.config.goal_tolerance_m:
            slack = self.config.goal_tolerance_m
            options = self._attach_options(p, free, labels, nodes, slack)
        return options, slack

    def _attach_options(
        self, p: np.ndarray, free: np.ndarray, labels: np.ndarray, nodes: _Nodes, slack: float
    ) -> dict[int, tuple[tuple[int, ...], float]]:
        """For each free-space component with a node within the attach radius of p and in
        sight of p: its nearest such node and the distance to it. In sight: the grid's SDF is
        at least -goal_tolerance along the segment (it holds the floor plane and closes open
        containers) and the segment crosses no triangle of the mesh beyond `slack` of p (the
        mesh resolves the walls and doors too thin for the grid)."""
        nv, cfg = self.node_voxel, self.config
        u = (p - np.asarray(self.grid.spec.origin)) / nv + nodes.offset
        r = math.ceil(cfg.attach_radius_m / nv) + 1
        lo = np.maximum(np.floor(u).astype(int) - r, 0)
        hi = np.minimum(np.floor(u).astype(int) + r + 2, free.shape)
        win = free[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        cand = np.argwhere(win) + lo
        dist = np.linalg.norm(self._node_pos(cand, nodes) - p, axis=1)
        keep = dist <= cfg.attach_radius_m + nv
        cand, dist = cand[keep], dist[keep]
        order = np.argsort(dist, kind="stable")
        cand, dist = cand[order], dist[order]
        lab = labels[tuple(cand.T)]
        todo = set(lab.tolist())
        out: dict[int, tuple[tuple[int, ...], float]] = {}
        step = 0.25 * self.grid.spec.voxel
        n_t = max(2, math.ceil((cfg.attach_radius_m + nv) / step) + 1)
        t = np.linspace(0.0, 1.0, n_t)
        i = 0
        while todo and i < len(cand):  # nearest first, in batches; most calls need one
            sl = np.s_[i : i + _SIGHT_BATCH]
            i += _SIGHT_BATCH
            c, d, lb = cand[sl], dist[sl], lab[sl]
            ask = np.isin(lb, list(todo))
            if not ask.any():
                continue
            c, d, lb = c[ask], d[ask], lb[ask]
            q = self._node_pos(c, nodes)
            seg = p + t[None, :, None] * (q - p)[:, None, :]  # [B, T, 3]
            sdf = self.grid.sample(seg)
            seen = np.all(sdf >= -cfg.goal_tolerance_m - _SIGHT_EPS_M, axis=1)
            seen[seen] = self._mesh_clear(p[None], q[seen], slack + _SIGHT_SKIP_M)
            for k in np.flatnonzero(seen):
                if int(lb[k]) in todo:
                    todo.discard(int(lb[k]))
                    out[int(lb[k])] = (tuple(int(v) for v in c[k]), float(d[k]))
            todo &= set(lab[i:].tolist())  # components with candidates left to try
        return out

    def end_effector_path(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        n_frames: int,
        body_height_m: float = 1.70,
        clearance: float | None = None,
    ) -> SuggestivePath:
        """Path of an end effector (hand, foot) from `start` to `goal`, [n_frames, 3].

        Raises `Unreachable` (goal) or `InvalidStart` (start) with the reason.
        """
        t0 = time.perf_counter()
        clearance = self.config.clearance_m if clearance is None else clearance
        start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
        cfg = self.config
        g_txt = "goal ({:.2f}, {:.2f}, {:.2f})".format(*goal)
        if not self.in_scene(goal):
            raise Unreachable(f"{g_txt} is outside the scene", reason="outside_scene")
        if not self.in_scene(start):
            raise InvalidStart("end-effector start is outside the scene", reason="outside_scene")
        depth = -float(self.grid.sample(goal[None])[0])
        if depth > cfg.goal_tolerance_m:
            raise Unreachable(
                f"{g_txt} is {depth:.2f} m inside an obstacle", reason="inside_obstacle"
            )
        reach = cfg.reach_height_ratio * body_height_m
        if goal[1] - self.floor.y > reach:
            raise Unreachable(
                f"{g_txt} is {goal[1] - self.floor.y:.2f} m above the floor; standing reach "
                f"for a {body_height_m:.2f} m body is {reach:.2f} m",
                reason="too_high",
            )
        nodes = self._lattice(np.stack([start, goal]))
        free, labels = nodes.free(clearance)
        # start and goal join the nearest free node in sight of them, of one common component
        at_goal, goal_slack = self._attach(goal, free, labels, nodes)
        if not at_goal:
            raise Unreachable(
                f"{g_txt} is enclosed: no free space with {clearance:.2f} m clearance within "
                f"{cfg.attach_radius_m:.2f} m of it and in sight of it",
                reason="enclosed",
            )
        at_start, start_slack = self._attach(start, free, labels, nodes)
        if not at_start:
            raise InvalidStart(
                "end-effector start has no free space around it", reason="inside_obstacle"
            )
        common = at_goal.keys() & at_start.keys()
        if not common:
            raise Unreachable(
                f"{g_txt} is enclosed: its free space is not connected to the start's",
                reason="enclosed",
            )
        best = min(common, key=lambda c: at_goal[c][1] + at_start[c][1])
        a_goal, a_start = at_goal[best][0], at_start[best][0]
        nodes_path, expanded = astar(free, a_start, a_goal)
        if not nodes_path:
            raise Unreachable(f"no free-space path to {g_txt}", reason="no_path")
        poly = np.vstack([start, self._node_pos(np.array(nodes_path), nodes), goal])
        ok = self._segment_ok_3d(clearance, (start, start_slack), (goal, goal_slack))
        poly = _smooth(_shortcut(poly, ok), ok, cfg.smoothing_iterations)
        dense = resample_polyline(poly, max(64, 4 * len(poly)))
        sdf = self.grid.sample(dense)
        return SuggestivePath(
            points=resample_polyline(poly, n_frames).astype(np.float32),
            waypoints=poly,
            length_m=_length(poly),
            min_clearance_m=float(sdf.min()),
            expanded=expanded,
            seconds=time.perf_counter() - t0,
            info={
                "node_voxel_m": self.node_voxel,
                "clearance_m": clearance,
                "lattice": list(free.shape),
            },
        )

    def _segment_ok_3d(self, clearance: float, *ends: tuple[np.ndarray, float]):
        """Segment test: SDF >= clearance along it, relaxed near the endpoints (start, goal:
        (point, slack), the slack they attached with, see `_attach`; they may lie on surfaces)
        to SDF >= -goal_tolerance as their sight lines are; with a mesh, the segment crosses no
        triangle except within an endpoint's slack."""
        step = 0.5 * self.grid.spec.voxel
        near = self.config.attach_radius_m + self.node_voxel

        def ok(a: np.ndarray, b: np.ndarray) -> bool:
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
            pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
            need = np.full(n, clearance)
            for e, _ in ends:
                d_e = np.linalg.norm(pts - e, axis=1)
                need = np.where(d_e <= near, -self.config.goal_tolerance_m, need)
            if not np.all(self.grid.sample(pts) >= need - 1e-6):
                return False
            trims = [
                next((sl + _SIGHT_SKIP_M for e, sl in ends if np.array_equal(p, e)), 0.0)
                for p in (a, b)
            ]
            return bool(self._mesh_clear(a[None], b[None], *trims)[0])

        return ok

    # ------------------------------------------------------------------ 2D
    def root_path(
        self, walk: WalkableMap, start: np.ndarray, goal: np.ndarray, n_frames: int
    ) -> SuggestivePath:
        """Ground-projected root path (y = floor) from a validated start to a standing spot
        within `reach_horizontal_m` of the goal's (x, z): [n_frames, 3]."""
        t0 = time.perf_counter()
        start = walk.validate_start(start)
        s = self.stride
        walk = walk.extended([start[[0, 2]], np.asarray(goal)[[0, 2]]], OPEN_FLOOR_MARGIN_M, s)
        free = walk.walkable[::s, ::s]
        labels = ndimage.label(free, structure=np.ones((3, 3)))[0]
        cell = walk.cell(start[0], start[2])
        a_start = (cell[0] // s, cell[1] // s)
        if not free[a_start]:  # the start is walkable at full resolution: take the next node
            cells = np.argwhere(free)
            if len(cells) == 0:
                raise Unreachable("the walkable area is too small to plan on", reason="no_path")
            near = cells[np.argmin(np.linalg.norm(cells - np.array(cell) / s, axis=1))]
            a_start = (int(near[0]), int(near[1]))
        xs, zs = walk.xs[::s], walk.zs[::s]
        same = np.argwhere(labels == labels[a_start])
        d = np.hypot(xs[same[:, 0]] - goal[0], zs[same[:, 1]] - goal[2])
        best = int(np.argmin(d))
        if d[best] > self.config.reach_horizontal_m:
            raise Unreachable(
                "no standing spot reachable from the start lies within "
                f"{self.config.reach_horizontal_m:.2f} m of the goal (nearest {d[best]:.2f} m)",
                reason="no_standing_spot",
            )
        a_goal = tuple(int(v) for v in same[best])
        nodes, expanded = astar(free, a_start, a_goal)
        idx = np.array(nodes)
        poly = np.stack([xs[idx[:, 0]], zs[idx[:, 1]]], axis=1)
        poly = np.vstack([start[[0, 2]], poly])

        def ok(a: np.ndarray, b: np.ndarray) -> bool:
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * walk.grid.spec.voxel))) + 1)
            pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
            return bool(np.all(walk.clearance_at(pts[:, 0], pts[:, 1]) >= walk.radius - 1e-6))

        poly = _smooth(_shortcut(poly, ok), ok, self.config.smoothing_iterations)
        dense = resample_polyline(poly, max(64, 4 * len(poly)))
        pts2 = resample_polyline(poly, n_frames)
        lift = np.insert(pts2, 1, walk.floor.y, axis=1)
        return SuggestivePath(
            points=lift.astype(np.float32),
            waypoints=np.insert(poly, 1, walk.floor.y, axis=1),
            length_m=_length(poly),
            min_clearance_m=float(walk.clearance_at(dense[:, 0], dense[:, 1]).min()),
            expanded=expanded,
            seconds=time.perf_counter() - t0,
            info={"radius_m": walk.radius, "goal_distance_m": float(d[best])},
        )


def _shortcut(poly: np.ndarray, ok) -> np.ndarray:
    """Greedy line-of-sight shortcutting: from each kept point, jump to the farthest visible."""
    out, i = [poly[0]], 0
    while i < len(poly) - 1:
        j = i + 1
        while j + 1 < len(poly) and ok(poly[i], poly[j + 1]):
            j += 1
        out.append(poly[j])
        i = j
    return np.array(out)


def _smooth(poly: np.ndarray, ok, iterations: int) -> np.ndarray:
    """Chaikin corner cutting (ends kept); a pass is dropped if it breaks the clearance."""
    for _ in range(iterations):
        if len(poly) < 3:
            break
        a, b = poly[:-1], poly[1:]
        cut = np.empty((2 * len(a), poly.shape[1]))
        cut[0::2], cut[1::2] = 0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b
        new = np.vstack([poly[0], cut[1:-1], poly[-1]])
        if not all(ok(p, q) for p, q in itertools.pairwise(new)):
            break
        poly = new
    return poly


def _length(poly: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
