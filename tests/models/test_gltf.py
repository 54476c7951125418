"""motion.glb (models/gltf.py): read back independently, skinned by hand, and validated with the
Khronos glTF-Validator (zero errors and zero warnings)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models.kinematics import fk
from models.rotations import axis_angle_to_matrix, matrix_to_6d
from models.settings import get_settings
from models.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, rest_positions
from tests.gltf_tools import Glb, assert_valid

BODY_DIR = get_settings().body_dir
if not (BODY_DIR / "3dobjs" / "base.obj").exists():
    pytest.skip(f"body data not found in {BODY_DIR}", allow_module_level=True)

from models.body.model import load_body  # noqa: E402
from models.gltf import decimate, motion_offsets, motion_to_glb, scene_to_glb  # noqa: E402

RW = JOINT_INDEX["right_wrist"]
FPS = 30


@pytest.fixture(scope="module")
def body():
    return load_body(BODY_DIR)


def make_motion(body, height_m: float = 1.85, n_frames: int = 45, seed: int = 0) -> dict:
    """A motion JSON from FK: smooth random joint rotations, the right arm swinging up, the
    root walking forward along +X while turning."""
    rng = np.random.default_rng(seed)
    aa = np.cumsum(rng.normal(0.0, 0.025, (n_frames, NUM_JOINTS, 3)), axis=0)
    t = np.linspace(0.0, 1.0, n_frames)
    aa[:, 0] = np.stack([np.zeros_like(t), 0.8 * t, np.zeros_like(t)], axis=1)  # yaw
    aa[:, JOINT_INDEX["right_shoulder"]] += np.stack([0 * t, 0 * t, 1.4 * t], axis=1)
    rot = axis_angle_to_matrix(torch.as_tensor(aa))
    root = torch.as_tensor(np.stack([1.2 * t, np.full_like(t, 0.98), 0.3 * t], axis=1))
    offsets = body.offsets_for_height(height_m)
    pos, _ = fk(rot, root, torch.as_tensor(offsets))
    return {
        "fps": FPS,
        "joint_names": list(JOINT_NAMES),
        "frames": n_frames,
        "positions": pos.tolist(),
        "rotations_6d": matrix_to_6d(rot).tolist(),
        "root_translation": root.tolist(),
        "goals": [
            {"joint": "right_wrist", "position": pos[-1, RW].tolist(), "frame": None},
            {"joint": "pelvis", "position": pos[-1, 0].tolist(), "frame": None},
        ],
        "key_joints": {"pelvis": pos[:, 0].tolist(), "right_wrist": pos[:, RW].tolist()},
        "_offsets": offsets,  # for the tests only; not part of the schema
        "_rot": rot,
        "_root": root,
    }


def _public(motion: dict) -> dict:
    return {k: v for k, v in motion.items() if not k.startswith("_")}


@pytest.fixture(scope="module")
def motion(body):
    return make_motion(body)


@pytest.fixture(scope="module")
def glb(body, motion):
    return motion_to_glb(_public(motion), body=body)


def test_offsets_derived_from_positions(body, motion):
    off = motion_offsets(_public(motion), body=body)
    np.testing.assert_allclose(off, motion["_offsets"], atol=1e-9)


@pytest.mark.parametrize("key", [0, 22, 44])
def test_skinned_mesh_follows_the_motion(body, motion, glb, key):
    g = Glb(glb)
    verts = g.skinned_vertices("body", key)
    # The same pose skinned by the body model (float32 in the file: sub-millimetre agreement).
    expected = body.skin(motion["_rot"][key], motion["_root"][key], motion["_offsets"]).numpy()
    assert np.abs(verts - expected).max() < 1e-3
    # The wrist region: rest vertices within 6 cm of the rest wrist joint.
    rest_v = g.accessor(g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    rest_wrist = rest_positions(motion["_offsets"])[RW]
    region = np.linalg.norm(rest_v - rest_wrist, axis=1) < 0.06
    assert region.sum() > 30
    rest_gap = np.linalg.norm(rest_v[region].mean(axis=0) - rest_wrist)
    wrist = np.asarray(motion["positions"][key][RW])
    assert np.linalg.norm(verts[region].mean(axis=0) - wrist) < rest_gap + 0.005
    # ... and not the wrist of another frame (the motion moves it by decimetres).
    other = np.asarray(motion["positions"][44 - key if key != 22 else 0][RW])
    assert np.linalg.norm(verts[region].mean(axis=0) - other) > 0.15


def test_skeleton_animation_and_skin_layout(motion, glb):
    g = Glb(glb)
    doc = g.doc
    names = [n.get("name") for n in doc["nodes"]]
    assert all(n in names for n in JOINT_NAMES)
    skin = doc["skins"][0]
    assert [names[i] for i in skin["joints"]] == list(JOINT_NAMES)
    # Child joint translations are the rest offsets; inverse binds undo the rest positions.
    for j in range(1, NUM_JOINTS):
        node = doc["nodes"][skin["joints"][j]]
        np.testing.assert_allclose(node["translation"], motion["_offsets"][j], atol=1e-6)
    ibm = g.accessor(skin["inverseBindMatrices"])
    np.testing.assert_allclose(ibm[:, :3, 3], -rest_positions(motion["_offsets"]), atol=1e-6)
    anim = doc["animations"]
    assert len(anim) == 1 and len(anim[0]["channels"]) == 1 + NUM_JOINTS
    assert {s["interpolation"] for s in anim[0]["samplers"]} == {"LINEAR"}
    times = g.accessor(anim[0]["samplers"][0]["input"])
    np.testing.assert_allclose(times, np.arange(motion["frames"]) / FPS, atol=1e-6)
    root = g.accessor(anim[0]["samplers"][0]["output"])
    np.testing.assert_allclose(root, motion["root_translation"], atol=1e-6)
    # At most four influences per vertex, normalized, on valid joints.
    prim = doc["meshes"][doc["nodes"][g.node_index("body")]["mesh"]]["primitives"][0]
    weights = g.accessor(prim["attributes"]["WEIGHTS_0"])
    joints = g.accessor(prim["attributes"]["JOINTS_0"])
    assert weights.shape[1] == 4 and joints.max() < NUM_JOINTS
    np.testing.assert_allclose(weights.sum(axis=1, dtype=np.float64), 1.0, atol=1e-6)
    assert (weights >= 0).all()


def test_markers_and_key_joint_paths(motion, glb):
    g = Glb(glb)
    nodes = {n["name"]: n for n in g.doc["nodes"]}
    np.testing.assert_allclose(
        nodes["goal_right_wrist"]["translation"], motion["goals"][0]["position"], atol=1e-9
    )
    assert "goal_pelvis" in nodes
    path = nodes["keyjoints_right_wrist"]
    prim = g.doc["meshes"][path["mesh"]]["primitives"][0]
    assert prim["mode"] == 3  # LINE_STRIP
    np.testing.assert_allclose(
        g.accessor(prim["attributes"]["POSITION"]), motion["key_joints"]["right_wrist"], atol=1e-5
    )
    bare = Glb(motion_to_glb(_public(motion), markers=False))
    assert not any(n["name"].startswith(("goal_", "keyjoints_")) for n in bare.doc["nodes"])


def test_offsets_key_and_height_scale_the_body(body, motion):
    """With `offsets` in the motion they are used as given; a taller skeleton, a taller mesh."""
    short = body.offsets_for_height(1.55)
    m = _public(motion) | {"offsets": short.tolist(), "body": {"height_m": 1.55}}
    g = Glb(motion_to_glb(m, body=body, markers=False))
    pos = g.doc["accessors"][g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert math.isclose(pos["max"][1] - pos["min"][1], 1.55, abs_tol=0.01)
    tall = Glb(motion_to_glb(_public(motion), body=body, markers=False))
    pos = tall.doc["accessors"][tall.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert math.isclose(pos["max"][1] - pos["min"][1], 1.85, abs_tol=0.01)
    # Neither positions nor offsets: the body's offsets for body.height_m.
    m = {k: v for k, v in m.items() if k not in ("offsets", "positions")}
    np.testing.assert_allclose(motion_offsets(m, body=body), short, atol=1e-12)


def test_decimate_keeps_the_shape_under_budget():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=1.0)  # 81,920 triangles
    v, f = decimate(sphere.vertices, sphere.faces, max_triangles=5000)
    assert 1000 < len(f) <= 5000 and f.max() < len(v)
    assert np.abs(np.linalg.norm(v, axis=1) - 1.0).max() < 0.05
    _same_v, same_f = decimate(sphere.vertices, sphere.faces, max_triangles=10**6)
    assert len(same_f) == len(sphere.faces)


def test_validator_zero_errors_zero_warnings(tmp_path, body, motion, glb):
    import trimesh

    room = trimesh.creation.box(extents=(4.0, 0.02, 4.0))
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.5)  # large: gets decimated
    sphere.apply_translation((1.0, 0.5, 1.0))
    scene = trimesh.util.concatenate([room, sphere])
    files = {
        "motion.glb": glb,
        "motion_bare.glb": motion_to_glb(_public(motion), body=body, markers=False),
        "motion_scene.glb": motion_to_glb(
            _public(motion), scene=scene, include_scene=True, body=body, max_scene_triangles=20_000
        ),
        "one_frame.glb": motion_to_glb(_public(make_motion(body, 1.6, n_frames=1)), body=body),
        "scene.glb": scene_to_glb(scene, max_triangles=20_000),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    reports = assert_valid(*(tmp_path / n for n in files))
    by_name = {r["file"].rsplit("/", 1)[-1]: r for r in reports}
    assert by_name["motion_scene.glb"]["info"]["hasSkins"]
    scene_tris = by_name["motion_scene.glb"]["info"]["totalTriangleCount"]
    body_tris = by_name["motion_bare.glb"]["info"]["totalTriangleCount"]
    assert 0 < scene_tris - body_tris <= 20_000
    assert len(Glb(files["motion_scene.glb"]).doc["animations"]) == 1


def test_the_goal_marker_is_a_closed_outward_sphere_of_its_radius():
    import trimesh

    from models.gltf import uv_sphere

    v, f = uv_sphere(0.04)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert 0.9 * 4 / 3 * np.pi * 0.04**3 < m.volume  # positive: the faces wind outward
    assert np.allclose(np.linalg.norm(v, axis=1), 0.04)
