"""Progressive distillation's target (models/diffusion/distillation.py, with the Stage 1
teacher of models/stage1/distill.py): one DDIM step from x_t with the student's target lands
where two teacher steps land."""

from pathlib import Path

import pytest
import torch

from models.diffusion import make_scheduler
from models.diffusion.distillation import ddim_move, narrow_student_of, two_step_target
from models.diffusion.schedule import cosine_schedule
from models.stage1.distill import imputing_teacher, width_loss
from models.stage1.model import KeyJointDenoiser, Stage1Config
from models.stage1.train import TrainingSet
from models.training import train_loop


def _teacher() -> KeyJointDenoiser:
    torch.manual_seed(0)
    model = KeyJointDenoiser(Stage1Config(base=8, emb_dim=16, bps_points=8, bps_width=4)).eval()
    for p in model.parameters():  # zero-initialized AdaGN / ControlNet convs: make them act
        torch.nn.init.normal_(p, std=0.05)
    return model


def test_one_ddim_step_to_the_target_lands_on_two_teacher_steps():
    teacher, sched = _teacher(), cosine_schedule(1000)
    c, n, b = teacher.config.channels, 120, 3
    gen = torch.Generator().manual_seed(1)
    x0 = torch.randn(b, c, n, generator=gen)
    mask = torch.zeros(b, c, n)
    mask[0, :, 0] = 1.0  # the first sample's start is given (imputed in both teacher steps)
    t, t_next = torch.tensor([999, 571, 143]), torch.tensor([856, 428, 0])
    x_t = sched.q_sample(x0, t, torch.randn(b, c, n, generator=gen)).float()
    shape = torch.zeros(b, 10)
    denoise = imputing_teacher(teacher, x0, mask, shape, None, None)
    target = two_step_target(denoise, sched, x_t, t, t_next)

    # the two teacher steps, one sample at a time, with the sampler's own DDIM scheduler
    for i in range(b):
        sl = slice(i, i + 1)
        mid = int((t[i] + t_next[i]) // 2)
        x = x_t[sl]
        for tt, nxt in ((int(t[i]), mid), (mid, int(t_next[i]))):
            pred = teacher(x, torch.tensor([tt]), x0[sl], mask[sl], shape[sl])
            if mask[i, 0, 0] > 0:
                pred = torch.cat([x0[sl, :, :1], pred[..., 1:]], -1)
            sch = make_scheduler("ddim", sched, 2)
            sch.timesteps = [tt, nxt]  # one hop of DDIM (eq. 12) from tt to nxt
            x = sch.step(pred, tt, x).prev_sample
        landed = ddim_move(sched, x_t[sl], target[sl], t[sl], t_next[sl])
        assert torch.allclose(landed, x, atol=1e-4), (i, (landed - x).abs().max())


def test_on_the_last_step_the_target_is_the_teachers_x0():
    teacher, sched = _teacher(), cosine_schedule(1000)
    c, n = teacher.config.channels, 120
    x0 = torch.randn(1, c, n)
    t, t_next = torch.tensor([0]), torch.tensor([-1])
    x_t = sched.q_sample(x0, t, torch.randn(1, c, n)).float()
    mask, shape = torch.zeros(1, c, n), torch.zeros(1, 10)
    denoise = imputing_teacher(teacher, x0, mask, shape, None, None)
    target = two_step_target(denoise, sched, x_t, t, t_next)
    with torch.no_grad():
        assert torch.allclose(target, teacher(x_t, t, x0, mask, shape), atol=1e-6)


def _narrow_pair() -> tuple[KeyJointDenoiser, KeyJointDenoiser]:
    torch.manual_seed(0)
    cfg = Stage1Config(frames=40, base=16, emb_dim=16, bps_points=8, bps_width=4)
    teacher = KeyJointDenoiser(cfg).eval()
    for p in teacher.parameters():  # zero-initialized AdaGN / ControlNet convs: make them act
        torch.nn.init.normal_(p, std=0.05)
        p.requires_grad_(False)
    teacher.mean.normal_()  # the student takes the teacher's normalization
    torch.manual_seed(1)
    student = narrow_student_of(teacher, Path("teacher.pt"), 8)
    assert student.config.base == 8 and torch.equal(student.mean, teacher.mean)
    return teacher, student


def _episodes(n: int = 6) -> TrainingSet:
    gen = torch.Generator().manual_seed(2)
    cfg = Stage1Config(frames=40, bps_points=8)
    k = len(cfg.joints)
    return TrainingSet(
        torch.randn(n, cfg.frames, k, 9, generator=gen),
        torch.zeros(n, 10),
        torch.randn(n, cfg.frames, 3, generator=gen),
        torch.rand(n, cfg.bps_samples, cfg.bps_points, generator=gen),
        True,
    )


def test_a_grid_distilled_teacher_has_no_narrow_student():
    teacher, _ = _narrow_pair()
    cfg = Stage1Config.from_dict({**teacher.config.to_dict(), "sampling_steps": 8})
    with pytest.raises(ValueError, match="distilled for 8 steps"):
        narrow_student_of(KeyJointDenoiser(cfg), Path("t.pt"), 8)


def test_the_narrow_student_learns_the_teachers_x0_not_the_datas():
    """`width_loss` (models/stage1/distill.py) trains the student toward the teacher's output
    under the same conditions: a few steps bring it closer to the teacher, and the loss is
    zero for a student that is the teacher."""
    teacher, student = _narrow_pair()
    ts = _episodes()
    grid = torch.tensor([999, 833, 666, 500, 333, 166])

    def loss_of(model: KeyJointDenoiser) -> float:
        fn = width_loss(teacher, model, ts, grid, 6, 0.5, torch.Generator().manual_seed(3))
        with torch.no_grad():
            return float(fn(0)[0])

    assert loss_of(teacher) == 0.0
    before = loss_of(student)
    fn = width_loss(teacher, student, ts, grid, 6, 0.5, torch.Generator().manual_seed(4))
    _, history = train_loop(student, fn, 40, 5.0, lr=3e-3, warmup=5, log=lambda _: None)
    assert loss_of(student) < 0.5 * before
    assert history[-1]["to_data"] > history[-1]["loss"]  # it fits the teacher, not the data
