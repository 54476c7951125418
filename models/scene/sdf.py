"""SDF grid construction: exact unsigned distance (libigl AABB tree) with the sign from
generalized winding numbers (Jacobson et al. 2013; libigl's fast winding number, Barill et al.
2018), evaluated per part class so that room shells and open sheets come out right.

Sign rule (see `parts.py` for the classes): a point is inside an obstacle when the summed winding
number of the SOLID, FLIPPED (reversed) and CAVITY parts exceeds 1/2, or when there are ENCLOSURE
parts and their summed winding number exceeds -1/2 (i.e. the point is outside every room shell;
inside a shell it is -1). Its value is then -d; elsewhere +d, minus half the sheet thickness
(max(`thin_thickness_m`, one voxel), so that the grid resolves every sheet) where the closest
triangle belongs to a THIN sheet. `d` is the exact distance to the nearest triangle of the
whole scene. For a scene on an implicit floor the half-space below the floor is added (min).
Inside overlapping solids `d` may be the distance to an internal face, which under-estimates the
depth of a penetration there; outside obstacles the value is exact at the grid points.

Cost control: the exact distance is computed at grid points within `exact_band_m` (at least 6
voxels) of a surface and upsampled from a 2x coarser exact lattice farther out. Winding numbers
are evaluated exactly at grid points within half a voxel of a surface (the sign can only change
between neighbouring points across a surface, and such a crossing puts one of the two within half
a voxel of it). The other points form 6-connected regions; winding numbers are evaluated on a
coarse lattice of them (points about `sign_lattice_m` apart, every 2nd at least) and on the small
pockets the lattice misses; a region
whose samples agree takes their sign. In a region whose samples disagree (a hole in an open part
lets the winding number cross 1/2 in free space) a point takes the lattice sign where the 8
lattice points around it agree and is evaluated exactly where they do not.

Known limitation, by design of winding numbers: an open container (a sink basin, an open-topped
box) is closed by a "soap film" across its opening, so its inside up to the rim counts as solid
and the field jumps from -d to +d across the film (d = distance to the nearest real surface).
Trilinear lookups in the cell that straddles such a film are off by up to 2d; these cells set the
max error figures of scenes like the kitchen, while rms and p99 stay at the voxel scale.
Resolution: solid parts thinner than about a voxel (a chair's 2 cm tubes at 4 cm) may have no
negative grid point and read slightly positive; open sheets are thickened to a voxel for that
reason, solids are not (that would dilate every obstacle).
"""

import threading

import igl
import numpy as np
from scipy import ndimage

from models.scene.config import SceneConfig
from models.scene.grid import GridSpec, SdfGrid
from models.scene.parts import PartKind, Parts
from models.scene.trees import track
from models.scene.walkable import Floor

# libigl's `fast_winding_number(V, F, Q)` defaults: Taylor order 2, accuracy scale 2
WINDING_ORDER, WINDING_ACCURACY = 2, 2.0


def grid_spec(vertices: np.ndarray, floor: Floor, config: SceneConfig) -> tuple[GridSpec, bool]:
    """Grid over the scene bounds plus margins (at least `grid_min_height_m` above the floor); a
    coarser voxel if the cell cap requires it.

    Returns the spec and whether the voxel was coarsened.
    """
    lo, hi = vertices.min(0), vertices.max(0)
    pad = np.full(3, config.grid_margin_m)
    if floor.kind == "implicit":
        pad[[0, 2]] += config.implicit_floor_pad_m
    lo, hi = lo - pad, hi + pad
    hi[1] = max(hi[1], floor.y + config.grid_min_height_m)  # room to stand next to low objects
    h = config.voxel_size_m

    def shape_for(voxel: float) -> np.ndarray:
        return np.ceil((hi - lo) / voxel).astype(np.int64) + 1

    coarsened = False
    if np.prod(shape_for(h)) > config.max_grid_cells:
        coarsened = True
        h = float(np.cbrt(np.prod(hi - lo) / config.max_grid_cells))
        h = np.ceil(h * 1000) / 1000
        while np.prod(shape_for(h)) > config.max_grid_cells:
            h += 0.001
    shape = tuple(int(s) for s in shape_for(h))
    return GridSpec(origin=tuple(float(v) for v in lo), voxel=float(h), shape=shape), coarsened


class SignedDistance:
    """Exact per-point evaluation of the sign rule and distance (the grid's reference).

    libigl's one-shot calls (`point_mesh_squared_distance`, `fast_winding_number`) build their
    tree on every call: 10-25 ms for the AABB tree and 5-17 ms for each winding-number
    hierarchy of a 10-35 k triangle scene, more than the query costs for the few thousand
    points of a motion's metrics. The trees are built once here, on first use (thread-safe),
    and queried with the same arithmetic (the same distances, triangles and winding numbers,
    bit for bit)."""

    def __init__(
        self,
        vertices: np.ndarray,
        parts: Parts,
        floor: Floor,
        config: SceneConfig,
        voxel: float = 0.0,
    ) -> None:
        # sheets get at least one voxel of thickness, else the grid cannot resolve them
        self.thin_half = 0.5 * max(config.thin_thickness_m, voxel)
        self.v = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(parts.faces, dtype=np.int64)
        self.thin = parts.face_kind() == PartKind.THIN
        self.sheet_faces = np.ascontiguousarray(self.faces[self.thin])
        self.solid = np.ascontiguousarray(
            parts.select(PartKind.SOLID, PartKind.FLIPPED, PartKind.CAVITY)
        )
        self.encl = np.ascontiguousarray(parts.select(PartKind.ENCLOSURE))
        self.floor, self.config = floor, config
        self._lock = threading.Lock()
        self._trees: dict[str, object] = {}

    def _tree(self, name: str):
        """The AABB tree of every face ("aabb") or of the thin sheets' ("sheet"), or the
        winding-number hierarchy of the solid / enclosure faces ("solid" / "encl"), built on
        first use."""
        tree = self._trees.get(name)
        if tree is None:
            with self._lock:
                tree = self._trees.get(name)
                if tree is None:
                    if name == "aabb":
                        tree = igl.AABB()
                        tree.init(self.v, self.faces)
                    elif name == "sheet":
                        tree = igl.AABB()
                        tree.init(self.v, self.sheet_faces)
                    else:
                        tree = igl.FastWindingNumberBVH()
                        tree.init(self.v, getattr(self, name), WINDING_ORDER)
                    self._trees[name] = tree
                    track(self)
        return tree

    def release_trees(self) -> None:
        with self._lock:
            self._trees.clear()

    def unsigned(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact distance to the nearest triangle and whether that triangle is a thin sheet."""
        q = np.ascontiguousarray(p, dtype=np.float64)
        d2, idx, _ = self._tree("aabb").squared_distance(self.v, self.faces, q)
        return np.sqrt(d2), self.thin[idx]

    def sheet_distance(self, p: np.ndarray) -> np.ndarray:
        """Exact distance to the nearest thin-sheet triangle (inf in a scene without sheets)."""
        if not len(self.sheet_faces):
            return np.full(len(p), np.inf)
        q = np.ascontiguousarray(p, dtype=np.float64)
        d2, _, _ = self._tree("sheet").squared_distance(self.v, self.sheet_faces, q)
        return np.sqrt(d2)

    def occupied(self, p: np.ndarray) -> np.ndarray:
        p = np.ascontiguousarray(p, dtype=np.float64)
        occ = np.zeros(len(p), dtype=bool)
        if len(p) == 0:
            return occ
        if len(self.solid):
            occ |= self._tree("solid").winding_number(p, WINDING_ACCURACY) > 0.5
        if len(self.encl):
            occ |= self._tree("encl").winding_number(p, WINDING_ACCURACY) > -0.5
        return occ

    def combine(self, d: np.ndarray, thin: np.ndarray, occ: np.ndarray, y: np.ndarray):
        sdf = np.where(occ, -d, d - self.thin_half * thin)
        if self.floor.kind == "implicit":
            sdf = np.minimum(sdf, y - self.floor.y)
        return sdf

    def __call__(self, p: np.ndarray) -> np.ndarray:
        d, thin = self.unsigned(p)
        return self.combine(d, thin, self.occupied(p), p[:, 1])


def build_sdf(sd: SignedDistance, spec: GridSpec, config: SceneConfig) -> SdfGrid:
    """The SDF on every grid point, float32 [nx, ny, nz] (stored as float16 by the cache)."""
    pts = spec.points()
    d, thin = _grid_unsigned(sd, pts, spec, config)
    occ = _grid_occupancy(sd, pts, d, spec, config)
    sdf = sd.combine(d, thin, occ, pts[:, 1]).astype(np.float32).reshape(spec.shape)
    return SdfGrid(sdf, spec)


def _grid_unsigned(sd: SignedDistance, pts: np.ndarray, spec: GridSpec, config: SceneConfig):
    """Exact distance at grid points within `exact_band_m` (at least 6 voxels) of a surface;
    farther out, trilinear upsampling of the exact distance on the 2x coarser lattice (the
    distance field is smooth and 1-Lipschitz there; this halves the work at 4 cm)."""
    if config.exact_band_m <= 0 or min(spec.shape) < 3:
        return sd.unsigned(pts)
    shape = np.asarray(spec.shape)
    coarse = GridSpec(spec.origin, 2 * spec.voxel, tuple(int(s) for s in (shape + 2) // 2))
    d_c, thin_c = sd.unsigned(coarse.points())
    d = _upsample2(d_c.reshape(coarse.shape), spec.shape).reshape(-1)
    thin = _upsample2(thin_c.reshape(coarse.shape).astype(np.float32), spec.shape).reshape(-1)
    thin = thin > 0.5
    band = np.flatnonzero(d < max(config.exact_band_m, 6 * spec.voxel))
    d[band], thin[band] = sd.unsigned(pts[band])
    return d, thin


def _upsample2(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Separable linear 2x upsampling (values at even indices kept), cropped to `shape`."""
    for axis, n in enumerate(shape):
        a = np.moveaxis(a, axis, 0)
        out = np.empty((2 * len(a) - 1, *a.shape[1:]), dtype=a.dtype)
        out[::2] = a
        out[1::2] = 0.5 * (a[:-1] + a[1:])
        a = np.moveaxis(out[:n], 0, axis)
    return np.ascontiguousarray(a)


def _grid_occupancy(sd, pts, d, spec: GridSpec, config: SceneConfig) -> np.ndarray:
    shape, n_pts = spec.shape, len(pts)
    occ = np.zeros(n_pts, dtype=bool)
    known = d <= 0.55 * spec.voxel  # a sign change between 6-neighbours needs d <= voxel / 2
    occ[known] = sd.occupied(pts[known])
    labels, n = ndimage.label((~known).reshape(shape))
    labels = labels.reshape(-1)
    if n == 0:
        return occ
    # far points: a coarse lattice (about `sign_lattice_m` apart, plus the last points) ...
    stride = max(2, int(config.sign_lattice_m / spec.voxel + 1e-9))
    lattice = [np.unique(np.r_[np.arange(0, s, stride), s - 1]) for s in shape]
    lat_flat = np.ravel_multi_index(np.ix_(*lattice), shape).reshape(-1)
    todo = lat_flat[~known[lat_flat]]
    occ[todo] = sd.occupied(pts[todo])
    known[todo] = True
    # ... and every point of the small pockets the lattice misses (up to `sign_far_samples`
    # random points of each, if there are many)
    hit = np.zeros(n + 1, dtype=bool)
    hit[labels[todo]] = True
    far = np.flatnonzero(labels)
    pocket = far[~hit[labels[far]]]
    if len(pocket) > config.sign_far_samples * 16:
        rng = np.random.default_rng(0)
        pocket = pocket[rng.permutation(len(pocket))]
        pocket = pocket[np.argsort(labels[pocket], kind="stable")]
        lab = labels[pocket]
        first = np.searchsorted(lab, lab, side="left")
        pocket = pocket[np.arange(len(pocket)) - first < config.sign_far_samples]
    occ[pocket] = sd.occupied(pts[pocket])
    known[pocket] = True
    sampled = far[known[far]]
    s_lab, s_occ = labels[sampled], occ[sampled]
    n_true = np.bincount(s_lab, weights=s_occ, minlength=n + 1)
    n_all = np.bincount(s_lab, minlength=n + 1)
    uniform_occ = n_true == n_all
    mixed = (n_true > 0) & (n_true < n_all)
    rest = far[~known[far]]
    occ[rest] = uniform_occ[labels[rest]]
    rest = rest[mixed[labels[rest]]]
    if len(rest) == 0:
        return occ
    # in a region whose samples disagree (a hole lets the winding number cross 1/2 in free
    # space), a point takes the lattice value where the 8 lattice corners around it agree and
    # is evaluated exactly where they do not
    lat_occ = occ[lat_flat].reshape([len(a) for a in lattice])
    idx = np.unravel_index(rest, shape)
    cell = [
        np.clip(np.searchsorted(a, i, side="right") - 1, 0, len(a) - 2)
        for a, i in zip(lattice, idx, strict=True)
    ]
    corners = np.stack(
        [
            lat_occ[cell[0] + a, cell[1] + b, cell[2] + c]
            for a in (0, 1)
            for b in (0, 1)
            for c in (0, 1)
        ]
    )
    agree = corners.min(0) == corners.max(0)
    occ[rest[agree]] = corners[0, agree]
    unsure = rest[~agree]
    occ[unsure] = sd.occupied(pts[unsure])
    return occ


def accuracy(
    grid: SdfGrid, sd: SignedDistance, config: SceneConfig, n_points: int | None = None
) -> dict[str, float]:
    """Error of the stored grid against exact evaluation within `accuracy_band_m` of surfaces.

    `vs_exact_*`: grid (float16, trilinear) against the same sign rule evaluated at the point
    (pure discretization error). `vs_libigl_magnitude_*`: |grid| against libigl's exact
    unsigned distance (with an implicit floor plane added; includes the thin-sheet offset and
    soap films, see the module docstring). `vs_libigl_sign_
    agreement`: fraction of points where the sign matches `igl.signed_distance` with its fast
    winding number sign over the whole soup (room-shell interiors, which that calls solid,
    disagree on purpose; points less than a voxel above an implicit floor, which libigl does not
    know, are left out).
    """
    n_points = n_points or config.accuracy_points
    rng = np.random.default_rng(1)
    tri = sd.v[sd.faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), size=n_points, p=area / area.sum())
    x = np.einsum("pk,pkd->pd", rng.dirichlet(np.ones(3), n_points), tri[pick])
    direction = rng.normal(size=(n_points, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    p = x + direction * rng.uniform(0, config.accuracy_band_m, size=(n_points, 1))
    p = p[grid.spec.contains(p)]
    ref = sd(p)
    d, _ = sd.unsigned(p)
    p, ref = p[d <= config.accuracy_band_m], ref[d <= config.accuracy_band_m]
    got = grid.sample(p).astype(np.float64)
    err = got - ref
    unsigned, _, _, _ = igl.signed_distance(
        p, sd.v, sd.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_UNSIGNED
    )
    signed, _, _, _ = igl.signed_distance(
        p, sd.v, sd.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER
    )
    if sd.floor.kind == "implicit":  # the floor plane is part of the scene's surfaces
        unsigned = np.minimum(unsigned, np.abs(p[:, 1] - sd.floor.y))
    mag = np.abs(got) - unsigned
    above = np.ones(len(p), bool)
    if sd.floor.kind == "implicit":
        above = p[:, 1] > sd.floor.y + grid.spec.voxel
    return {
        "points": len(p),
        "vs_exact_rms_m": float(np.sqrt(np.mean(err**2))),
        "vs_exact_p99_m": float(np.quantile(np.abs(err), 0.99)),
        "vs_exact_max_m": float(np.abs(err).max()),
        "vs_libigl_magnitude_rms_m": float(np.sqrt(np.mean(mag**2))),
        "vs_libigl_magnitude_max_m": float(np.abs(mag).max()),
        "vs_libigl_sign_agreement": float(np.mean((got >= 0)[above] == (signed >= 0)[above])),
    }
