"""The trained Stage 1 model with its sampler: determinism and goal guidance in a scene."""

import numpy as np
import pytest
import torch

from models.environment import BoxEnvironment, Frame
from models.request import GuidanceConfig
from models.settings import get_settings
from models.stage1.checkpoint import load_stage1, stage1_path
from models.stage1.guidance import Goal, Objective
from models.stage1.sampler import Stage1Sampler
from tests.data import needs_body

pytestmark = needs_body


@pytest.fixture(scope="module")
def sampler():
    torch.set_num_threads(2)
    model, box = load_stage1(stage1_path("reach", get_settings().checkpoint_dir))
    return Stage1Sampler(model, box)


def _start(sampler) -> torch.Tensor:
    from models.pipeline import Pipeline  # the default standing pose on a 1.70 m body

    pipe = Pipeline.load(threads=2)
    off = pipe.body.offsets_for_height(1.70)
    from models.request import BodySpec, GoalSpec, JobRequest, StartSpec

    req = JobRequest(
        start=StartSpec(position=[0, 0]),
        goals=[GoalSpec(joint="right_wrist", position=[0.3, 1.0, 0.6])],
        body=BodySpec(),
    )
    rot6d, root = pipe.validator.start_pose_of(req, off)
    rot6d, root = torch.as_tensor(rot6d).float(), torch.as_tensor(root).float()
    return pipe._start_key_features(rot6d, root, off, sampler.model.config.joints)[0], off


def _objective(sampler, goal, **cfg) -> Objective:
    from models.skeleton import shape_vector

    start, off = _start(sampler)
    env = BoxEnvironment(np.array([[0.6, 0.4, 0.9, 0.3, 0.4, 0.3, 0.0]]))  # a crate ahead-right
    return Objective(
        GuidanceConfig(**cfg),
        env,
        Frame((0.0, 0.0, 0.0), 0.0),
        sampler.box_mlp,
        torch.from_numpy(shape_vector(off)).float(),
        start,
        [Goal(1, 119, np.asarray(goal, dtype=np.float64))],
    )


def test_sampling_is_deterministic_for_a_seed(sampler):
    obj = _objective(sampler, [0.3, 1.1, 0.7])
    a = sampler.sample(obj, 120, 2, steps=6, seed=3)
    b = sampler.sample(obj, 120, 2, steps=6, seed=3)
    c = sampler.sample(obj, 120, 2, steps=6, seed=4)
    assert torch.equal(a.features, b.features)
    assert not torch.allclose(a.features, c.features)


@pytest.mark.parametrize("goal", [[-0.45, 1.35, 0.55], [0.2, 0.6, 1.1]])
def test_guidance_alone_moves_the_wrist_onto_an_arbitrary_goal(sampler, goal):
    """Goals only in the guidance (not the model's condition; no imputation, smoothing or
    refinement): the guided samples end on the goal, the unguided ones do not."""
    common = {"condition_on_goals": False, "impute": False, "refine_steps": 0, "smooth_sigma": 0.0}
    guided = sampler.sample(_objective(sampler, goal, **common), 120, 3, steps=20, seed=0)
    free = sampler.sample(_objective(sampler, goal, w_goal=0.0, **common), 120, 3, steps=20, seed=0)
    err_g = guided.report["goal_error_m"]
    err_f = free.report["goal_error_m"]
    assert err_g.median() < 0.40  # guidance alone, 20 DDIM steps (the model's goal
    assert err_g.median() < 0.75 * err_f.median()  # condition and refinement do the rest)


def test_collision_guidance_clears_the_boxes(sampler):
    """A goal right behind the crate: with the collision term the boxes penetrate less."""
    goal = [0.45, 0.95, 1.35]
    on = sampler.sample(_objective(sampler, goal), 120, 4, steps=20, seed=1)
    off = sampler.sample(_objective(sampler, goal, collision=False), 120, 4, steps=20, seed=1)
    assert on.report["max_penetration_m"].mean() <= off.report["max_penetration_m"].mean() + 1e-4
    # best-of-N picks the lowest score
    score = on.report["goal_error_m"] + 2.0 * on.report["max_penetration_m"]
    assert on.best == int(torch.argmin(score))


def test_the_final_smoothing_removes_jitter_and_keeps_the_start():
    from models.stage1.sampler import smooth

    g = torch.Generator().manual_seed(0)
    t = torch.linspace(0, 1, 120)
    path = torch.stack([t, 0.5 * t**2, torch.zeros_like(t)], -1)  # a smooth reach
    feats = torch.zeros(1, 120, 2, 9)
    feats[0, :, :, :3] = path[:, None] + 0.01 * torch.randn(120, 2, 3, generator=g)
    feats[..., 3], feats[..., 7] = 1.0, 1.0  # identity 6D
    out = smooth(feats, 2.5, keep_start=True)

    def accel(x):
        return (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]).norm(dim=-1).mean()

    assert accel(out[..., :3]) < 0.2 * accel(feats[..., :3])
    assert torch.equal(out[:, 0], feats[:, 0])
    assert (out[0, :, :, :3] - path[:, None]).norm(dim=-1).max() < 0.03
