"""The torch-free validation and posing (models/validation.py, models/posing.py,
models/body/mesh.py): the same numbers as the torch code, the same refusals as the pipeline,
without torch (tests/test_layering.py checks that the API side imports none)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models import posing
from models.kinematics import fk
from models.request import JobRequest, PipelineError
from models.rotations import axis_angle_to_matrix, matrix_to_6d, sixd_to_matrix
from tests.data import needs_body


def _random_pose(seed: int, n: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    rot = axis_angle_to_matrix(0.6 * torch.randn(n, 22, 3, generator=g, dtype=torch.float64))
    root = torch.randn(n, 3, generator=g, dtype=torch.float64)
    return rot, root


def test_numpy_6d_and_fk_are_the_torch_ones():
    rot, root = _random_pose(0)
    d6 = matrix_to_6d(rot) + 0.05 * torch.randn((*rot.shape[:-2], 6), dtype=torch.float64)
    assert np.allclose(posing.sixd_to_matrix(d6.numpy()), sixd_to_matrix(d6).numpy(), atol=1e-12)
    assert np.allclose(posing.matrix_to_6d(rot.numpy()), matrix_to_6d(rot).numpy())
    off = torch.randn(22, 3, dtype=torch.float64) * 0.2
    pos_t, grot_t = fk(rot, root, off)
    pos, grot = posing.fk(rot.numpy(), root.numpy(), off.numpy())
    assert np.allclose(pos, pos_t.numpy(), atol=1e-12)
    assert np.allclose(grot, grot_t.numpy(), atol=1e-12)


@needs_body
def test_the_numpy_body_skins_as_the_torch_body():
    from models.body.model import load_body
    from models.settings import get_settings

    body = load_body(get_settings().body_dir)
    off = body.offsets_for_height(1.82, {"thigh": 1.1, "upper_arm": 0.9})
    rest_t = body.rest_vertices_for(torch.as_tensor(off)).numpy()
    assert np.allclose(body.rest_vertices_np(off), rest_t, atol=1e-9)
    rot, root = _random_pose(1, n=1)
    verts_t, pos_t, _ = body.skin_with_joints(rot, root, torch.as_tensor(off))
    verts, pos = body.pose_np(rot[0].numpy(), root[0].numpy(), off)
    assert np.allclose(verts, verts_t[0].numpy(), atol=1e-9)
    assert np.allclose(pos, pos_t[0].numpy(), atol=1e-12)


@needs_body
def test_the_validator_prepares_what_the_pipeline_did_in_torch():
    """The start pose, its root height (lowest vertex on the floor) and the feet's sole
    clearances from the numpy body, against the same quantities skinned in torch."""
    from models.body.model import load_body
    from models.settings import get_settings
    from models.skeleton import FEET
    from models.stage2.grounding import foot_vertex_ids
    from models.validation import Validator

    v = Validator.load()
    body = load_body(get_settings().body_dir)
    req = JobRequest(
        task="reach",
        start={"position": [0.0, 0.0], "facing_deg": 30.0},
        goals=[{"joint": "right_wrist", "position": [0.3, 1.0, 0.6]}],
        body={"height_m": 1.6},
    )
    off = v.offsets(req)
    rot6d, root = v.start_pose_of(req, off)
    m = sixd_to_matrix(torch.as_tensor(rot6d))
    assert abs(float(torch.atan2(m[0, 0, 2], m[0, 2, 2]))) < 1e-9  # faces +Z
    verts, pos, _ = body.skin_with_joints(m[None], torch.as_tensor(root)[None], torch.tensor(off))
    assert float(verts[0, :, 1].min()) == pytest.approx(0.0, abs=1e-9)  # soles on the floor
    feet = foot_vertex_ids(body)
    clear = v.sole_height(m.numpy(), off)[1]
    for k, j in enumerate(FEET):
        sole = float(verts[0, feet[k % 2], 1].min())
        assert clear[k] == pytest.approx(float(pos[0, j, 1]) - sole, abs=1e-9)


@needs_body
def test_the_validator_refuses_what_the_pipeline_refuses():
    from models.environment import BoxEnvironment
    from models.validation import Validator

    v = Validator.load()
    env = BoxEnvironment(np.array([[0.0, 1.0, 2.0, 2.0, 1.0, 0.05, 0.0]]))  # a wall at z = 2
    base = {
        "task": "reach",
        "start": {"position": [0.0, 0.0]},
        "goals": [{"joint": "right_wrist", "position": [0.3, 1.0, 0.8]}],
    }
    assert v.validate(env, JobRequest(**base)) is not None
    cases = [
        ({"goals": [{"joint": "left_wrist", "position": [0.3, 1.0, 0.8]}]}, "invalid_goal"),
        ({"goals": [{"joint": "right_wrist", "position": [9.0, 1.0, 0.0]}]}, "too_far"),
        ({"body": {"segment_scales": {"thigh": 1.5}}}, "invalid_body"),
        ({"start": {"position": [0.0, 2.0]}}, "inside_obstacle"),
    ]
    for change, code in cases:
        with pytest.raises(PipelineError) as e:
            v.validate(env, JobRequest(**{**base, **change}))
        assert e.value.code == code, (change, e.value.code, e.value.detail)
