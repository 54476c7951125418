"""The real-scene reach set: seeded episodes on the meshes of shared/data/scenes.

Per mesh, feasible episodes: a goal on a horizontal top (a hand 5-10 cm above it, found by a
ray cast straight down) or on a vertical front (5-10 cm in front of it, a horizontal ray cast at
the mesh), 0.45-1.85 m above the floor, with at least `GOAL_CLEARANCE_M` of free space around it
and a standing spot on free floor within arm's reach that sees the goal; a start on free floor
1-4 m from the goal (a clear column of body radius), facing any direction. Free space is judged
by the exact signed distance (`models.skinned_metrics.exact_sdf`), not by the planner the
episodes test. Plus infeasible episodes that must be refused with their code: a goal inside an
obstacle, one above reach, a start inside furniture, a goal too far for the duration and one
enclosed (free space inside the closed fridge, which no ray out of it escapes).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from models.environment import SceneEnvironment
from models.scene.scene import Scene
from models.skinned_metrics import exact_sdf

GOAL_HEIGHTS_M = (0.45, 1.85)
START_DISTANCE_M = (1.0, 4.0)
GOAL_CLEARANCE_M = 0.04
BODY_RADIUS_M = 0.25
STAND_REACH_M = 0.55  # a standing spot this close (horizontally) to the goal
SIGHT_STOP_M = 0.03  # the sight line from a standing shoulder ends this short of the goal
ABOVE_REACH_M = 2.40  # an "above reach" goal at least this high (a 1.70 m body reaches 2.2)


@dataclass(frozen=True)
class RealMesh:
    name: str
    files: tuple[str, ...]  # relative to shared/data/scenes; the first is the mesh
    up_axis: str = "y"
    episodes: int = 10
    infeasible: tuple[str, ...] = ()  # kinds from INFEASIBLE


MESHES = (
    RealMesh(
        "adept_kitchen",
        ("adept_kitchen/adept_kitchen_assembled_visual_yup.glb",),
        episodes=12,
        infeasible=("inside_obstacle", "too_far"),
    ),
    RealMesh(
        "furnished_living_room",
        ("drake_furnished_living_room_composite/furnished_living_room_geometry_yup.glb",),
        episodes=12,
        infeasible=("start_inside",),
    ),
    RealMesh(
        "wooden_bookshelf",
        (
            "polyhaven_wooden_bookshelf_worn/wooden_bookshelf_worn_1k.gltf",
            "polyhaven_wooden_bookshelf_worn/wooden_bookshelf_worn.bin",
        ),
        episodes=10,
        infeasible=("above_reach",),
    ),
    RealMesh(
        "wooden_table",
        (
            "polyhaven_wooden_table_02/wooden_table_02_1k.gltf",
            "polyhaven_wooden_table_02/wooden_table_02.bin",
        ),
        episodes=10,
        infeasible=("too_far",),
    ),
    RealMesh(
        "habitat_fridge",
        ("habitat_fridge/fridge_assembled_closed_yup.glb",),
        episodes=10,
        infeasible=("enclosed",),  # its walls are too thin for a point "well inside" them
    ),
    RealMesh(
        "painted_cabinet",
        (
            "polyhaven_painted_wooden_cabinet/painted_wooden_cabinet_1k.gltf",
            "polyhaven_painted_wooden_cabinet/painted_wooden_cabinet.bin",
        ),
        episodes=8,
    ),
    RealMesh(
        "painted_cabinet_02",
        (
            "polyhaven_painted_wooden_cabinet_02/painted_wooden_cabinet_02_1k.gltf",
            "polyhaven_painted_wooden_cabinet_02/painted_wooden_cabinet_02.bin",
        ),
        episodes=8,
        infeasible=("above_reach",),
    ),
)
# infeasible kind -> the refusal code the service must answer with
INFEASIBLE = {
    "inside_obstacle": "inside_obstacle",
    "above_reach": "too_high",
    "start_inside": "inside_obstacle",
    "too_far": "too_far",
    "enclosed": "enclosed",
}


@dataclass
class Episode:
    mesh: str
    index: int
    kind: str  # top | front | an INFEASIBLE kind
    start: list[float]  # [x, z]
    facing_deg: float
    goal: list[float]
    frames: int = 120
    expect: str | None = None  # refusal code, None: feasible
    info: dict = field(default_factory=dict)

    def request(self, scene_id: str, seed: int = 0) -> dict:
        return {
            "scene_id": scene_id,
            "task": "reach",
            "start": {"position": self.start, "facing_deg": self.facing_deg},
            "goals": [{"joint": "right_wrist", "position": self.goal}],
            "frames": self.frames,
            "seed": seed,
        }

    def as_dict(self) -> dict:
        return asdict(self)


def _free(env: SceneEnvironment, pts: np.ndarray) -> np.ndarray:
    return exact_sdf(env, np.asarray(pts, dtype=np.float64).reshape(-1, 3))


def _columns_free(
    env: SceneEnvironment, xz: np.ndarray, floor: float, radius: float = BODY_RADIUS_M
) -> np.ndarray:
    """(C,) for candidate floor spots xz (C, 2): a clear standing column, the exact SDF >=
    radius from 0.3 m up to 1.7 m (the floor itself is not an obstacle there)."""
    ys = floor + np.linspace(0.3, 1.7, 8)
    c = len(xz)
    pts = np.stack([np.repeat(xz[:, 0], 8), np.tile(ys, c), np.repeat(xz[:, 1], 8)], -1)
    return (_free(env, pts).reshape(c, 8) >= radius).all(1)


def _ring(
    center: np.ndarray, r: tuple[float, float], n: int, rng: np.random.Generator
) -> np.ndarray:
    a, d = rng.uniform(0, 2 * np.pi, n), rng.uniform(*r, n)
    return np.stack([center[0] + d * np.cos(a), center[2] + d * np.sin(a)], -1)


def _standing_spot(
    env: SceneEnvironment, goal: np.ndarray, floor: float, rng: np.random.Generator
) -> bool:
    """A clear standing column within `STAND_REACH_M` of the goal from whose shoulder the goal
    is in sight (the exact SDF positive along the segment up to `SIGHT_STOP_M` before it): a
    goal on a backsplash behind a wall, with the only floor near it on the wall's far side, is
    no reach."""
    spots = _ring(goal, (0.25, STAND_REACH_M), 40, rng)
    spots = spots[_columns_free(env, spots, floor, 0.18)]
    if len(spots) == 0:
        return False
    shoulder_y = float(np.clip(goal[1] + 0.3, floor + 0.9, floor + 1.4))
    a = np.stack([spots[:, 0], np.full(len(spots), shoulder_y), spots[:, 1]], -1)
    u = goal - a
    t = np.linspace(0.0, 1.0, 12)[None, :, None]
    stop = 1.0 - SIGHT_STOP_M / np.linalg.norm(u, axis=1)[:, None, None]
    seg = a[:, None] + t * stop * u[:, None]
    return bool((_free(env, seg).reshape(len(spots), -1) > 0.0).all(1).any())


def _open(scene: Scene, pts: np.ndarray) -> np.ndarray:
    """(P,) whether each point sees out of the mesh along one of 8 horizontal rays or straight
    up: the inside of a closed fridge is free space but not open (its rays all hit a wall)."""
    a = np.arange(8) * np.pi / 4
    dirs = np.concatenate([np.stack([np.cos(a), 0 * a, np.sin(a)], -1), [[0.0, 1.0, 0.0]]])
    o = np.repeat(pts, len(dirs), axis=0)
    d = np.tile(dirs, (len(pts), 1))
    hit = scene.mesh.ray.intersects_any(o, d).reshape(len(pts), len(dirs))
    return ~hit.all(1)


def _top_goals(env: SceneEnvironment, n: int, rng: np.random.Generator) -> np.ndarray:
    """Up to n goals 5-10 cm above horizontal tops under random vertical rays (K, 3), each
    cast straight down from the height cap in open free space (`_open`; in a room, free space)
    onto the first surface under it."""
    scene = env.scene
    lo, hi = np.asarray(scene.meta["bounds"])
    floor = scene.floor.y
    origins = np.stack(
        [
            rng.uniform(lo[0], hi[0], n),
            np.full(n, floor + GOAL_HEIGHTS_M[1] - 0.05),
            rng.uniform(lo[2], hi[2], n),
        ],
        -1,
    )
    origins = origins[_free(env, origins) > 0.05]
    if scene.floor.kind != "mesh":  # a room's shell encloses everything in it
        origins = origins[_open(scene, origins)]
    dirs = np.tile([0.0, -1.0, 0.0], (len(origins), 1))
    locs, ray, tri = scene.mesh.ray.intersects_location(origins, dirs)
    out = []
    for r in np.unique(ray):
        k = np.flatnonzero(ray == r)
        k = k[np.argmax(locs[k, 1])]  # the first surface under the ray
        if scene.mesh.face_normals[tri[k]][1] >= 0.9:
            out.append(locs[k] + np.array([0.0, rng.uniform(0.05, 0.10), 0.0]))
    return np.array(out).reshape(-1, 3)


def _front_goals(env: SceneEnvironment, n: int, rng: np.random.Generator) -> np.ndarray:
    """Up to n goals 5-10 cm in front of vertical faces hit by horizontal rays (K, 3)."""
    scene = env.scene
    lo, hi = np.asarray(scene.meta["bounds"])
    c = 0.5 * (lo + hi)
    a = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.cos(a), np.zeros(n), np.sin(a)], -1)
    side = np.stack([-d[:, 2], np.zeros(n), d[:, 0]], -1)
    span = 0.5 * float(np.linalg.norm((hi - lo)[[0, 2]]))
    if scene.floor.kind == "mesh":  # a room: cast from inside it, at the furniture and walls
        origins = rng.uniform(lo + 0.3, hi - 0.3, (n, 3))
    else:  # furniture on an open floor: cast from outside, at it
        origins = c - d * (span + 1.0) + side * (rng.uniform(-0.6, 0.6, n) * span)[:, None]
    origins[:, 1] = scene.floor.y + rng.uniform(*GOAL_HEIGHTS_M, n)
    locs, ray, tri = scene.mesh.ray.intersects_location(origins, d)
    out = []
    for r in np.unique(ray):
        k = np.flatnonzero(ray == r)
        k = k[np.argmin(np.linalg.norm(locs[k] - origins[r], axis=1))]  # the first hit
        nrm = scene.mesh.face_normals[tri[k]]
        if abs(nrm[1]) > 0.3:
            continue
        n_h = np.array([nrm[0], 0.0, nrm[2]]) / max(1e-9, math.hypot(nrm[0], nrm[2]))
        if n_h @ d[r] > 0:  # a face seen from behind: the outward side faces the ray
            n_h = -n_h
        out.append(locs[k] + n_h * rng.uniform(0.05, 0.10))
    return np.array(out).reshape(-1, 3)


def _start_for(
    env: SceneEnvironment, goal: np.ndarray, floor: float, rng: np.random.Generator
) -> tuple[list[float], float] | None:
    cand = _ring(goal, START_DISTANCE_M, 60, rng)
    ok = np.flatnonzero(_columns_free(env, cand, floor))
    if len(ok) == 0:
        return None
    x, z = cand[ok[0]]
    return [round(float(x), 3), round(float(z), 3)], round(float(rng.uniform(-180, 180)), 1)


def _usable(env: SceneEnvironment, goals: np.ndarray, floor: float) -> np.ndarray:
    """Goals in the height range with free space around them (exact SDF), one batched call."""
    if len(goals) == 0:
        return goals
    h = goals[:, 1] - floor
    goals = goals[(h >= GOAL_HEIGHTS_M[0]) & (h <= GOAL_HEIGHTS_M[1])]
    if len(goals) == 0:
        return goals
    return goals[_free(env, goals) >= GOAL_CLEARANCE_M]


def feasible_episodes(mesh: RealMesh, scene: Scene, seed: int) -> list[Episode]:
    env = SceneEnvironment(scene)
    rng = np.random.default_rng(seed)
    floor = scene.floor.y
    out: list[Episode] = []
    for round_ in range(30):  # rounds of batched candidates
        for kind in ("top", "front"):
            want = (mesh.episodes + (kind == "top")) // 2 - sum(e.kind == kind for e in out)
            if round_ >= 20:  # a mesh without usable tops (a fridge taller than the cap)
                want = mesh.episodes - len(out)
            if want <= 0:
                continue
            cands = (_top_goals if kind == "top" else _front_goals)(env, 200, rng)
            for goal in _usable(env, cands, floor)[: 4 * want]:
                if want <= 0:
                    break
                if not _standing_spot(env, goal, floor, rng):
                    continue
                start = _start_for(env, goal, floor, rng)
                if start is None:
                    continue
                goal_r = [round(float(v), 4) for v in goal]
                out.append(
                    Episode(
                        mesh.name,
                        len(out),
                        kind,
                        start[0],
                        start[1],
                        goal_r,
                        info={"height_m": round(float(goal[1] - floor), 3)},
                    )
                )
                want -= 1
        if len(out) >= mesh.episodes:
            break
    return out


def infeasible_episodes(mesh: RealMesh, scene: Scene, seed: int) -> list[Episode]:
    env = SceneEnvironment(scene)
    rng = np.random.default_rng(seed + 1)
    lo, hi = np.asarray(scene.meta["bounds"])
    floor = scene.floor.y
    out: list[Episode] = []
    pts = rng.uniform(lo, hi, (800, 3))
    pts[:, 1] = floor + rng.uniform(0.5, 1.2, len(pts))
    inside = list(pts[_free(env, pts) < -0.05])  # well inside an obstacle
    for kind in mesh.infeasible:
        ep = None
        for _ in range(200):
            if kind in ("inside_obstacle", "start_inside"):
                if not inside:
                    break
                p = inside.pop()
                if kind == "inside_obstacle":
                    s = _start_for(env, p, floor, rng)
                    if s is not None:
                        ep = Episode(
                            mesh.name, 100 + len(out), kind, s[0], s[1], p.round(4).tolist()
                        )
                else:
                    tops = _usable(env, _top_goals(env, 50, rng), floor)
                    g = tops[0] if len(tops) else None
                    if g is not None:
                        ep = Episode(
                            mesh.name,
                            100 + len(out),
                            kind,
                            [round(float(p[0]), 3), round(float(p[2]), 3)],
                            0.0,
                            g.round(4).tolist(),
                        )
            elif kind == "enclosed":
                q = rng.uniform(lo, hi, (400, 3))
                q = q[_free(env, q) >= 0.08]
                q = q[~_open(scene, q)] if len(q) else q
                if len(q):
                    s = _start_for(env, q[0], floor, rng)
                    if s is not None:
                        ep = Episode(
                            mesh.name, 100 + len(out), kind, s[0], s[1], q[0].round(4).tolist()
                        )
            elif kind == "above_reach":
                x, z = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[2] + hi[2])
                g = np.array([x, max(hi[1] + 0.08, floor + ABOVE_REACH_M), z])
                s = _start_for(env, g, floor, rng)
                if s is not None:
                    ep = Episode(mesh.name, 100 + len(out), kind, s[0], s[1], g.round(4).tolist())
            elif kind == "too_far":
                tops = _usable(env, _top_goals(env, 50, rng), floor)
                if len(tops) == 0:
                    continue
                g = tops[0]
                a = rng.uniform(0, 2 * np.pi)
                x, z = g[0] + 3.5 * math.cos(a), g[2] + 3.5 * math.sin(a)
                if _columns_free(env, np.array([[x, z]]), floor)[0]:
                    ep = Episode(
                        mesh.name,
                        100 + len(out),
                        kind,
                        [round(float(x), 3), round(float(z), 3)],
                        0.0,
                        g.round(4).tolist(),
                        frames=30,
                    )
            if ep is not None:
                break
        if ep is not None:
            ep.expect = INFEASIBLE[kind]
            out.append(ep)
    return out
