"""The retargeted CMU dataset: exact FK, mb/daz agreement, constant bones, heights, split."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from cli.app import app
from models.bvh import read_bvh
from models.data.agreement import compare_files
from models.data.build import paired_takes
from models.data.clips import fk_numpy, load_clip, resample
from models.data.split import load_split, split_of
from models.kinematics import fk_6d
from models.retarget import retarget
from models.skeleton import PARENTS, standing_height

KINDS = {"mb": "mb/02/02_01.bvh", "daz": "daz/13/13_10.bvh", "asf": "daz/16/16_01.bvh"}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_fk_of_retargeted_rotations_reproduces_source_joints(mocap_dir, kind):
    rt = retarget(read_bvh(mocap_dir / KINDS[kind]))
    assert rt.kind == kind
    pos = fk_numpy(rt.local_rot, rt.root_translation, rt.offsets)
    assert np.abs(pos - rt.positions).max() < 1e-3


def test_fk_of_stored_6d_reproduces_stored_positions_for_every_clip(dataset):
    worst = 0.0
    for c in range(len(dataset.clips)):
        a = dataset.clip_arrays(c)
        pos, _ = fk_6d(
            torch.from_numpy(np.array(a["rot6d"])).double(),
            torch.from_numpy(np.array(a["root"])).double(),
            torch.from_numpy(np.array(a["offsets"])).double(),
        )
        worst = max(worst, float(np.abs(pos.numpy() - np.asarray(a["positions"])).max()))
    assert worst < 1e-3, worst


def test_bone_lengths_are_constant_over_every_clip(dataset):
    for c in range(len(dataset.clips)):
        p = np.asarray(dataset.clip_arrays(c)["positions"])
        for j, par in enumerate(PARENTS):
            if par >= 0:
                length = np.linalg.norm(p[:, j] - p[:, par], axis=-1)
                assert length.std() < 1e-4, (dataset.clips[c]["name"], j)


def test_subject_heights_are_plausible(dataset):
    heights = standing_height(np.asarray(dataset.offsets))
    assert heights.min() >= 1.5 and heights.max() <= 1.95, (heights.min(), heights.max())


def test_feet_are_on_the_floor(dataset):
    for c in range(len(dataset.clips)):
        meta = dataset.clips[c]
        if meta["category"] in ("climb",):
            continue
        toes = np.asarray(dataset.clip_arrays(c)["positions"])[:, [10, 11], 1].min(axis=1)
        assert abs(np.percentile(toes, 5) - 0.03) < 1e-3, meta["name"]
        assert toes.min() > -0.08, meta["name"]


def test_mb_and_daz_conversions_of_the_same_takes_agree(mocap_dir, take_index):
    pairs = paired_takes(mocap_dir)
    assert len(pairs) == 42
    rows = [compare_files(a, b, take_index[a.stem]) for a, b in pairs[::7]]
    for r in rows:
        assert r["frames"] > 100
        # limbs point the same way (thigh, shin, upper arm): what retargeting controls
        per_bone = r["bone_angle_per_bone_deg"]
        for bone in (
            "left_knee",
            "right_knee",
            "left_ankle",
            "right_ankle",
            "left_elbow",
            "right_elbow",
        ):
            assert per_bone[bone] < 15.0, (r["take"], bone, per_bone[bone])
        # one skeleton, both clips' rotations: a few cm (see models/data/agreement.py)
        assert r["pose_m"] < 0.10, r


def test_resample_takes_every_fourth_frame_or_interpolates(mocap_dir, take_index):
    rt = retarget(read_bvh(mocap_dir / KINDS["mb"]))
    _, _, pos = resample(rt.local_rot, rt.root_translation, rt.positions, 120, 30)
    assert np.allclose(pos, rt.positions[::4])
    rot, _root, pos = resample(rt.local_rot, rt.root_translation, rt.positions, 120, 40)
    assert len(pos) == (len(rt.positions) - 1) // 3 + 1
    assert np.allclose(rot[1], rt.local_rot[3], atol=1e-9)


def test_raw_amc2bvh_files_use_the_index_frame_rate(mocap_dir, take_index):
    clip = load_clip(mocap_dir / "daz/16/16_01.bvh", take_index["16_01"])
    raw = read_bvh(mocap_dir / "daz/16/16_01.bvh")
    assert abs(raw.frame_time - 1 / 30) < 1e-4  # the header is wrong ...
    assert clip.frames == (raw.frames - 1) // 4 + 1  # ... the index's 120 fps is used


def test_split_is_subject_level_and_covers_the_tasks(dataset):
    split = load_split()
    by = {s: [c for c in dataset.clips if c["split"] == s] for s in ("train", "val", "test")}
    train_subjects = {c["subject"] for c in by["train"]}
    assert not train_subjects & set(split["test"]["subjects"])
    assert not train_subjects & set(split["val"]["subjects"])
    names = {s: {c["name"] for c in rows} for s, rows in by.items()}
    assert not names["train"] & names["test"] and not names["val"] & names["test"]
    test_cats = {c["category"] for c in by["test"]}
    assert {"walk", "climb", "reach"} <= test_cats
    assert split_of("12_01", split) == "test" and split_of("02_01", split) == "train"


def test_build_is_cached_until_an_input_changes(dataset, mocap_dir, settings):
    from models.data.build import build

    again = build(mocap_dir, settings.cache_dir)
    assert again.key == dataset.key and again.build_seconds == dataset.build_seconds


def test_data_card_cli_prints_one_json_object(dataset):
    result = CliRunner().invoke(app, ["data", "card", "--json"])
    assert result.exit_code == 0, result.output
    card = json.loads(result.stdout)
    assert card["clips"] == len(dataset.clips)
    assert set(card["splits"]) == {"train", "val", "test"}
    assert card["splits"]["train"]["windows"] > 1000
    assert card["minutes"] > 15
