"""BVH reader / writer."""

import numpy as np
import pytest
import roma
import torch

from models.bvh import BvhError, read_bvh, write_bvh
from models.kinematics import fk
from models.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, canonical_directions

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0 1 0 0 0 0 90 0 0
1 1 0 0 0 0 0 90 0
"""


def test_reader_parses_channels_and_end_sites(tmp_path):
    path = tmp_path / "small.bvh"
    path.write_text(SMALL)
    clip = read_bvh(path)
    assert clip.names == ["Hips", "Arm"]
    assert clip.frames == 2
    assert np.allclose(clip.joints[1].end_site, [0, 1, 0])
    rot, pos = clip.global_transforms()
    assert np.allclose(pos[:, 1], [[1, 1, 0], [2, 1, 0]])
    # frame 0: Arm's Z rotation by 90 deg turns its End Site (0, 1, 0) to (-1, 0, 0)
    assert np.allclose(rot[0, 1] @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    # frame 1: a 90 deg X rotation turns (0, 1, 0) to (0, 0, 1)
    assert np.allclose(rot[1, 1] @ [0, 1, 0], [0, 0, 1], atol=1e-12)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\n", "no MOTION"),
        (SMALL.replace("Frames: 2", "Frames: 3"), "header says 3 frames"),
        (SMALL.replace("0 1 0 0 0 0 90 0 0", "0 1 0 0 0 0 90 0"), "do not fill"),
        (SMALL.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), "malformed"),
    ],
)
def test_reader_rejects_malformed_files_with_a_reason(tmp_path, text, reason):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(BvhError, match=reason):
        read_bvh(path)


def _random_motion(frames=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    rot = roma.random_rotmat((frames, NUM_JOINTS), generator=g).double()
    root = torch.randn(frames, 3, generator=g, dtype=torch.float64)
    offsets = torch.from_numpy(canonical_directions() * 0.15)
    return rot, root, offsets


def test_writer_round_trip_recovers_positions(tmp_path):
    rot, root, offsets = _random_motion()
    path = tmp_path / "out.bvh"
    write_bvh(
        path, list(JOINT_NAMES), list(PARENTS), offsets.numpy(), rot.numpy(), root.numpy(), fps=30
    )
    clip = read_bvh(path)
    assert clip.frames == 12 and abs(clip.frame_time - 1 / 30) < 1e-7
    _, pos = clip.global_transforms()
    order = [clip.index(n) for n in JOINT_NAMES]
    expected, _ = fk(rot, root, offsets)
    assert np.abs(pos[:, order] - expected.numpy()).max() < 1e-3


def test_written_file_opens_in_an_independent_parser(tmp_path):
    from bvh import Bvh  # the `bvh` package from PyPI

    rot, root, offsets = _random_motion(frames=5, seed=4)
    path = tmp_path / "out.bvh"
    write_bvh(
        path, list(JOINT_NAMES), list(PARENTS), offsets.numpy(), rot.numpy(), root.numpy(), fps=30
    )
    mocap = Bvh(path.read_text())
    assert mocap.nframes == 5
    assert abs(mocap.frame_time - 1 / 30) < 1e-6
    assert mocap.get_joints_names() == [n for n in _dfs_order()]
    assert mocap.joint_offset("left_elbow") == pytest.approx(tuple(offsets[18].tolist()), abs=1e-5)
    x = mocap.frame_joint_channel(3, "pelvis", "Xposition")
    assert x == pytest.approx(float(root[3, 0]), abs=1e-5)


def _dfs_order():
    kids = {j: [c for c, p in enumerate(PARENTS) if p == j] for j in range(NUM_JOINTS)}
    out = []

    def visit(j):
        out.append(JOINT_NAMES[j])
        for c in kids[j]:
            visit(c)

    visit(0)
    return out
