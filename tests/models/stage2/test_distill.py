"""Stage 2's progressive distillation (models/stage2/distill.py): the teacher's x_0 carries
what the sampler imputes, one DDIM step to the target lands on two such teacher steps, and a
student samples its own grid only."""

import pytest
import torch

from models.diffusion import make_scheduler
from models.diffusion.distillation import ddim_move, student_of, two_step_target
from models.diffusion.schedule import cosine_schedule
from models.skeleton import SHAPE_DIM
from models.stage2.distill import impute
from models.stage2.model import ROOT_SLICE, ROT_CH, MotionDenoiser, Stage2Config


def _teacher() -> MotionDenoiser:
    torch.manual_seed(0)
    model = MotionDenoiser(Stage2Config(base=8, emb_dim=16)).eval()
    for p in model.parameters():  # zero-initialized AdaGN / ControlNet convs: make them act
        torch.nn.init.normal_(p, std=0.05)
    return model


def test_impute_sets_the_root_where_the_pelvis_is_given_and_the_start_frame():
    b, d, n = 2, Stage2Config().motion_channels, 8
    pred, x0, root = torch.randn(b, d, n), torch.randn(b, d, n), torch.randn(b, 3, n)
    out = impute(pred, x0, root, torch.tensor([True, False]))
    assert torch.equal(out[0, ROOT_SLICE, 1:], root[0, :, 1:])  # pelvis given: its root
    assert torch.equal(out[1, ROOT_SLICE, 1:], pred[1, ROOT_SLICE, 1:])  # not given: the model's
    assert torch.equal(out[:, : ROT_CH + 3, 0], x0[:, : ROT_CH + 3, 0])  # the start frame
    assert torch.equal(out[:, ROT_CH + 3 :], pred[:, ROT_CH + 3 :])  # contacts untouched
    assert torch.equal(out[:, :ROT_CH, 1:], pred[:, :ROT_CH, 1:])


def test_one_ddim_step_to_the_target_lands_on_two_imputing_teacher_steps():
    teacher, sched = _teacher(), cosine_schedule(1000)
    c, n, b = teacher.config.motion_channels, 16, 2
    gen = torch.Generator().manual_seed(1)
    x0 = torch.randn(b, c, n, generator=gen)
    shape = torch.zeros(b, SHAPE_DIM)
    hint = teacher.hint(torch.randn(b, n, 5, 9, generator=gen), torch.ones(b, 5))
    root = torch.randn(b, 3, n, generator=gen)
    has = torch.tensor([True, False])
    t, t_next = torch.tensor([999, 333]), torch.tensor([666, 0])
    x_t = sched.q_sample(x0, t, torch.randn(b, c, n, generator=gen)).float()

    def denoise(x, tt):
        return impute(teacher(x, tt, shape, hint), x0, root, has)

    target = two_step_target(denoise, sched, x_t, t, t_next)
    for i in range(b):  # the two teacher steps with the sampler's own DDIM scheduler
        sl = slice(i, i + 1)
        mid = int((t[i] + t_next[i]) // 2)
        x = x_t[sl]
        for tt, nxt in ((int(t[i]), mid), (mid, int(t_next[i]))):
            with torch.no_grad():
                pred = impute(
                    teacher(x, torch.tensor([tt]), shape[sl], hint[sl]), x0[sl], root[sl], has[sl]
                )
            sch = make_scheduler("ddim", sched, 2)
            sch.timesteps = [tt, nxt]
            x = sch.step(pred, tt, x).prev_sample
        landed = ddim_move(sched, x_t[sl], target[sl], t[sl], t_next[sl])
        assert torch.allclose(landed, x, atol=1e-4), (i, (landed - x).abs().max())


def test_a_distilled_stage2_samples_its_own_grid_only():
    from models.stage2.sampler import Stage2Sampler

    student = Stage2Sampler(MotionDenoiser(Stage2Config(base=8, emb_dim=16, sampling_steps=4)))
    shape, offsets = torch.zeros(SHAPE_DIM), torch.zeros(22, 3)
    assert student.sample(shape, offsets, 8, steps=4).rot6d.shape == (1, 8, 22, 6)
    for steps, kind in ((10, "ddim"), (4, "ddpm")):
        with pytest.raises(ValueError, match="distilled for DDIM-4"):
            student.sample(shape, offsets, 8, steps=steps, kind=kind)


def test_the_student_is_a_trainable_copy_for_its_grid_and_a_student_is_no_teacher(tmp_path):
    teacher = _teacher()
    student = student_of(teacher, tmp_path / "stage2.pt", 4)
    assert student.config.sampling_steps == 4 and teacher.config.sampling_steps == 0
    assert all(
        torch.equal(a, b) for a, b in zip(student.parameters(), teacher.parameters(), strict=True)
    )
    assert not any(p.requires_grad for p in teacher.parameters())
    assert all(p.requires_grad for p in student.parameters())
    with pytest.raises(ValueError, match="itself distilled"):
        student_of(student, tmp_path / "stage2_ddim4.pt", 2)
