"""Every tunable of the scene package, in one pydantic object with documented defaults.

The object is built once by the caller (CLI, worker, service) and passed into the functions and
constructors of this package; nothing in `models.scene` reads the environment itself.
Units are meters, +Y up (see shared/DESIGN.md).
"""

import hashlib
import json

from pydantic import BaseModel, ConfigDict, Field

PROCESSING_VERSION = "scene-v1"
"""Bumped whenever a change to the code changes what is computed for the same input; part of
every content address, so old cache entries stop matching instead of being served stale."""


class SceneConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    # ---- upload validation (become the API's 413 / 415 / 422) ----
    max_file_bytes: int = Field(200 * 2**20, description="Largest upload (bytes) accepted.")
    max_archive_bytes: int = Field(
        500 * 2**20, description="Largest total size a zip may expand to (zip-bomb guard)."
    )
    max_archive_members: int = Field(2000, description="Most files a zip may hold.")
    max_triangles: int = Field(2_000_000, description="Most triangles a scene may have.")
    max_extent_m: float = Field(100.0, description="Largest bounding-box side accepted (m).")
    min_extent_m: float = Field(0.1, description="Smallest largest-side accepted (m).")

    # ---- geometry canonicalization ----
    weld_tolerance_m: float = Field(
        1e-5,
        description="Vertices are snapped to this grid and merged (weld); also the "
        "quantum of the content address, so re-exports of one scene hash alike.",
    )

    # ---- SDF grid ----
    voxel_size_m: float = Field(0.04, description="SDF grid spacing when the cell cap allows.")
    grid_margin_m: float = Field(0.2, description="Free border added around the scene bounds.")
    grid_min_height_m: float = Field(
        2.5, description="The grid reaches at least this high above the floor (a body's space)."
    )
    max_grid_cells: int = Field(
        4_000_000,
        description="Cap on SDF grid points; larger scenes get a coarser voxel, "
        "chosen automatically and reported as `voxel_coarsened`.",
    )
    exact_band_m: float = Field(
        0.25,
        description="Exact point-mesh distance at grid points this close to a surface; "
        "farther ones are upsampled from a 2x coarser exact lattice (0 = exact everywhere).",
    )
    thin_thickness_m: float = Field(
        0.02,
        description="Open sheets (single-sided walls, curtains, planes) become slabs this "
        "thick, or one voxel if thicker: SDF = unsigned distance - thickness / 2.",
    )
    probe_samples: int = Field(64, description="Surface probes per part for classification.")
    probe_offset_m: float = Field(
        0.002, description="Probes sit this far either side of a part's surface."
    )
    enclosure_min_horizontal_m: float = Field(
        1.5, description="An inward-facing closed part at least this wide (x and z) ..."
    )
    enclosure_min_height_m: float = Field(
        1.9, description="... and this tall is a room shell: its inside is free space."
    )
    sign_far_samples: int = Field(
        64,
        description="Winding-number samples per far-from-surface region, in addition to "
        "the lattice (see `sdf.py`).",
    )
    sign_lattice_m: float = Field(
        0.16,
        description="Spacing of the lattice on which far regions' winding numbers are "
        "evaluated (every 4th point at 4 cm; every 2nd at least).",
    )
    accuracy_points: int = Field(
        20_000,
        description="Random points within `accuracy_band_m` of surfaces used to report "
        "the grid's error against per-point exact evaluation.",
    )
    accuracy_band_m: float = Field(0.5, description="Distance band of the accuracy report.")

    # ---- floor and walkable map ----
    floor_normal_min_y: float = Field(0.9, description="Faces this upward-facing can be floor.")
    floor_bin_m: float = Field(0.02, description="Height histogram bin for floor detection.")
    floor_min_coverage: float = Field(
        0.2,
        description="A floor covers at least this fraction of the scene footprint; "
        "otherwise the scene stands on an implicit floor plane at its lowest point.",
    )
    floor_min_area_m2: float = Field(
        6.0, description="... and at least this area, so furniture tops are not floors."
    )
    implicit_floor_pad_m: float = Field(
        1.5,
        description="Extra horizontal border around free-standing objects (implicit floor) "
        "so that a character can stand next to them.",
    )
    open_floor_extent_m: float = Field(
        20.0,
        description="A scene without a room shell stands on an open floor: free floor "
        "continues this far (horizontally) beyond the SDF grid, so starts and paths may lie "
        "there; farther is `outside_scene`. 20 m covers the longest request (12 s at 1.5 m/s "
        "plus arm reach), so the duration check (`too_far`) is what refuses far starts.",
    )
    body_height_m: float = Field(1.8, description="Top of the body capsule above the floor.")
    step_height_m: float = Field(0.15, description="Obstacles lower than this can be stepped on.")
    body_radius_m: float = Field(0.25, description="Default character (capsule) radius.")

    # ---- suggestive paths ----
    path_voxel_m: float = Field(0.08, description="A* node spacing (a multiple of the voxel).")
    clearance_m: float = Field(0.05, description="End-effector path clearance from obstacles.")
    attach_radius_m: float = Field(
        0.35, description="Start / goal may lie this far from free space (goals on surfaces)."
    )
    goal_tolerance_m: float = Field(
        0.03, description="A goal deeper than this inside an obstacle is refused."
    )
    reach_height_ratio: float = Field(
        1.3, description="Standing reach height = ratio * body height (about 2.2 m at 1.70 m)."
    )
    reach_horizontal_m: float = Field(
        0.7, description="Most horizontal distance from the standing root to a hand goal."
    )
    smoothing_iterations: int = Field(2, description="Chaikin corner-cutting passes.")

    # ---- BPS (Prokudin et al. 2019) ----
    bps_points: int = Field(256, description="Basis points, uniform in a ball.")
    bps_radius_m: float = Field(1.0, description="Radius of the basis ball.")
    bps_seed: int = Field(0, description="Seed of the fixed basis.")
    bps_path_samples: int = Field(8, description="Basis placements along a path.")

    # ---- cache ----
    cache_budget_bytes: int = Field(
        4 * 2**30, description="Local blob-store size budget; least recently used evicted."
    )

    def fingerprint(self) -> str:
        """Hash of the fields that change what is built and cached for a scene.

        Upload limits, query-time options (paths, walkable radius) and the cache budget are left
        out, so changing them does not invalidate the cache.
        """
        fields = {k: v for k, v in self.model_dump().items() if k in _BUILD_FIELDS}
        blob = json.dumps({"version": PROCESSING_VERSION, **fields}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


_BUILD_FIELDS = frozenset(
    {
        "weld_tolerance_m",
        "voxel_size_m",
        "grid_margin_m",
        "grid_min_height_m",
        "max_grid_cells",
        "thin_thickness_m",
        "exact_band_m",
        "probe_samples",
        "probe_offset_m",
        "enclosure_min_horizontal_m",
        "enclosure_min_height_m",
        "sign_far_samples",
        "sign_lattice_m",
        "accuracy_band_m",
        "floor_normal_min_y",
        "floor_bin_m",
        "floor_min_coverage",
        "floor_min_area_m2",
        "implicit_floor_pad_m",
        "bps_points",
        "bps_radius_m",
        "bps_seed",
    }
)
