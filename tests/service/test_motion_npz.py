"""GET /v1/jobs/{id}/motion.npz: the AMASS-style export of a succeeded job's motion, checked
against its motion.json (FK of `poses` + `offsets` from `trans` gives `positions`)."""

from __future__ import annotations

import io

import numpy as np
from scipy.spatial.transform import Rotation

from models.skeleton import PARENTS
from tests.service.conftest import job_body, wait_job


def _fk(poses: np.ndarray, trans: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    f = len(poses)
    local = Rotation.from_rotvec(poses.reshape(-1, 3)).as_matrix().reshape(f, 22, 3, 3)
    glob = np.zeros_like(local)
    pos = np.zeros((f, 22, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            glob[:, j], pos[:, j] = local[:, j], trans
        else:
            glob[:, j] = glob[:, p] @ local[:, j]
            pos[:, j] = pos[:, p] + glob[:, p] @ offsets[j]
    return pos


def test_motion_npz_is_the_motion_in_amass_style(room):
    client, scene_id = room
    job = client.post("/v1/jobs", json=job_body(scene_id, samples=2)).json()
    done = wait_job(client, job["id"])
    assert done["status"] == "succeeded", done
    assert done["links"]["motion_npz"] == f"/v1/jobs/{job['id']}/motion.npz"

    for sample in (0, 1):
        r = client.get(done["links"]["motion_npz"], params={"sample": sample})
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "application/octet-stream"
        assert f'filename="{job["id"]}-{sample}.npz"' in r.headers["content-disposition"]
        motion = client.get(done["links"]["motion_json"], params={"sample": sample}).json()
        with np.load(io.BytesIO(r.content)) as npz:
            poses, trans = npz["poses"], npz["trans"]
            assert poses.shape == (motion["frames"], 66) and poses.dtype == np.float32
            np.testing.assert_array_equal(npz["root_orient"], poses[:, :3])
            np.testing.assert_array_equal(npz["pose_body"], poses[:, 3:])
            np.testing.assert_allclose(trans, motion["root_translation"], atol=1e-6)
            assert float(npz["mocap_framerate"]) == 30.0 and str(npz["up_axis"]) == "y"
            assert list(npz["joint_names"]) == motion["joint_names"]
            assert list(npz["parents"]) == motion["parents"]
            offsets = npz["offsets"].astype(np.float64)
            pos = _fk(poses.astype(np.float64), trans.astype(np.float64), offsets)
        want = np.asarray(motion["positions"])
        assert np.abs(pos - want).max() < 1e-4
        assert np.abs(want[:, 1:] - want[:, :1]).std() > 0.01  # the pose is not all one point

    r = client.get(done["links"]["motion_npz"], params={"sample": 2})
    assert r.status_code == 404 and r.json()["code"] == "sample_not_found"
