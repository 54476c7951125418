"""Noise schedule and samplers, checked against their closed forms with an oracle x_0."""

import pytest
import torch

from models.diffusion import make_scheduler
from models.diffusion.ddim import DDIMScheduler
from models.diffusion.ddpm import DDPMScheduler
from models.diffusion.dpmsolver import DPMSolverPlusPlusScheduler
from models.diffusion.schedule import cosine_schedule
from models.diffusion.scheduler import Scheduler


def test_cosine_schedule_is_monotone_and_ends_near_pure_noise():
    s = cosine_schedule(1000)
    abar = s.alphas_cumprod
    assert (abar[1:] < abar[:-1]).all()
    assert abar[0] > 0.9999 and abar[-1] < 1e-4
    assert (s.betas <= 0.999).all() and (s.betas > 0).all()


def test_q_sample_has_the_forward_marginal():
    s = cosine_schedule(100)
    g = torch.Generator().manual_seed(0)
    x0 = torch.full((20000, 1), 2.0, dtype=torch.float64)
    t = torch.full((20000,), 40)
    xt = s.q_sample(x0, t, torch.randn(x0.shape, generator=g, dtype=torch.float64))
    a = s.abar(torch.tensor(40))
    assert xt.mean().item() == pytest.approx(2.0 * a.sqrt().item(), abs=0.02)
    assert xt.var().item() == pytest.approx(1 - a.item(), abs=0.02)
    eps = s.eps_from_x0(xt, x0, t)
    assert eps.mean().abs() < 0.03


def test_ddim_with_an_oracle_x0_lands_on_x0_deterministically():
    s = cosine_schedule(1000)
    target = torch.randn(4, 7, 9, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    sched = DDIMScheduler(s, num_inference_steps=10, eta=0.0)
    assert sched.timesteps[0] == 999 and sched.timesteps[-1] == 0 and len(sched.timesteps) == 10
    x = torch.randn(target.shape, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    for t in sched.timesteps:
        x = sched.step(target, t, x).prev_sample
    assert torch.allclose(x, target, atol=1e-6)


def test_ddpm_posterior_matches_the_closed_form_and_is_seeded():
    s = cosine_schedule(50)
    sched = DDPMScheduler(s)
    x0 = torch.ones(2, 3, dtype=torch.float64)
    xt = torch.zeros(2, 3, dtype=torch.float64)
    t = 20
    mean, var = sched.posterior(xt, x0, t)
    abar, abar_prev, beta = s.alphas_cumprod[t], s.alphas_cumprod[t - 1], s.betas[t]
    assert torch.allclose(mean, (abar_prev.sqrt() * beta / (1 - abar)).expand(2, 3))
    assert torch.allclose(var, (1 - abar_prev) / (1 - abar) * beta)
    a = sched.step(x0, t, xt, torch.Generator().manual_seed(5)).prev_sample
    b = sched.step(x0, t, xt, torch.Generator().manual_seed(5)).prev_sample
    assert torch.equal(a, b)
    assert torch.equal(sched.step(x0, 0, xt).prev_sample, sched.posterior(xt, x0, 0)[0])


def test_ddpm_with_an_oracle_x0_converges_to_x0():
    s = cosine_schedule(100)
    sched = DDPMScheduler(s)
    target = torch.randn(3, 5, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    g = torch.Generator().manual_seed(4)
    x = torch.randn(target.shape, generator=g, dtype=torch.float64)
    for t in sched.timesteps:
        x = sched.step(target, t, x, g).prev_sample
    assert torch.allclose(x, target, atol=1e-3)


def test_ddim_rejects_bad_step_counts():
    with pytest.raises(ValueError):
        DDIMScheduler(cosine_schedule(10), num_inference_steps=11)


def test_respaced_ddpm_uses_the_respaced_betas_and_lands_on_x0():
    s = cosine_schedule(1000)
    sched = DDPMScheduler(s, num_inference_steps=100)
    assert len(sched.timesteps) == 100 and sched.timesteps[0] == 999 and sched.timesteps[-1] == 0
    t, t_prev = sched.timesteps[10], sched.timesteps[11]
    x0 = torch.ones(2, 3, dtype=torch.float64)
    xt = torch.zeros(2, 3, dtype=torch.float64)
    mean, var = sched.posterior(xt, x0, t)
    abar, abar_prev = s.alphas_cumprod[t], s.alphas_cumprod[t_prev]
    beta = 1 - abar / abar_prev  # the respaced beta of Nichol & Dhariwal, sec. 4
    assert torch.allclose(mean, (abar_prev.sqrt() * beta / (1 - abar)).expand(2, 3))
    assert torch.allclose(var, (1 - abar_prev) / (1 - abar) * beta)
    target = torch.randn(3, 5, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    g = torch.Generator().manual_seed(4)
    x = torch.randn(target.shape, generator=g, dtype=torch.float64)
    for t in sched.timesteps:
        x = sched.step(target, t, x, g).prev_sample
    assert torch.allclose(x, target, atol=1e-9)  # the last step (to t = -1) is noise-free


def test_make_scheduler_builds_every_kind_and_rejects_unknown_ones():
    s = cosine_schedule(100)
    ddim = make_scheduler("ddim", s, 10)
    assert isinstance(ddim, DDIMScheduler) and ddim.eta == 0.0 and len(ddim.timesteps) == 10
    ddpm = make_scheduler("ddpm", s, 20)
    assert isinstance(ddpm, DDPMScheduler) and isinstance(ddpm, Scheduler)
    assert ddpm.timesteps == DDPMScheduler(s, 20).timesteps
    dpm = make_scheduler("dpmpp", s, 6)
    assert isinstance(dpm, DPMSolverPlusPlusScheduler)
    assert dpm.timesteps == DDIMScheduler(s, 6).timesteps
    with pytest.raises(ValueError, match="unknown sampler"):
        make_scheduler("euler", s, 10)


def _gaussian_x0(mu: float, sd: float, s):
    """The exact x_0 predictor E[x_0 | x_t] of 1-D data N(mu, sd^2) under schedule s."""

    def x0(x: torch.Tensor, t: int) -> torch.Tensor:
        abar = s.alphas_cumprod[t]
        a, var = abar.sqrt(), 1 - abar
        return mu + a * sd**2 / (abar * sd**2 + var) * (x - a * mu)

    return x0


def _solve(sched, x0_fn, x: torch.Tensor) -> torch.Tensor:
    for t in sched.timesteps:
        x = sched.step(x0_fn(x, t), t, x).prev_sample
    return x


def test_dpm_solver_first_step_is_ddim_and_an_oracle_x0_lands_on_it():
    s = cosine_schedule(1000)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 4, generator=g, dtype=torch.float64)
    x0 = torch.randn(3, 4, generator=g, dtype=torch.float64)
    dpm, ddim = DPMSolverPlusPlusScheduler(s, 6), DDIMScheduler(s, 6)
    t = dpm.timesteps[0]
    a, b = dpm.step(x0, t, x), ddim.step(x0, t, x)
    assert a.order == 1 and torch.allclose(a.prev_sample, b.prev_sample, atol=1e-12)
    t1 = dpm.timesteps[1]
    assert dpm.step(x0, t1, a.prev_sample).order == 2  # from the second step on
    # a constant x_0 makes the second-order term vanish: the DDIM path, ending on x_0
    dpm = DPMSolverPlusPlusScheduler(s, 6)
    y = x
    for t in dpm.timesteps:
        out = dpm.step(x0, t, y)
        ref = DDIMScheduler(s, 6).step(x0, t, y).prev_sample
        assert torch.allclose(out.prev_sample, ref, atol=1e-9)
        y = out.prev_sample
    assert torch.equal(y, x0)


def test_dpm_solver_follows_the_probability_flow_ode_closer_than_ddim():
    """For Gaussian data the probability-flow ODE is solved in closed form: the standardized
    sample (x_t - alpha_t mu) / sqrt(abar_t sd^2 + 1 - abar_t) is constant along it. At few
    steps the second-order solver lands nearer that endpoint than DDIM (first order)."""
    s = cosine_schedule(1000)
    mu, sd = 0.0, 1.0  # the denoisers' data are normalized
    x0_fn = _gaussian_x0(mu, sd, s)
    x_T = torch.randn(512, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    abar = s.alphas_cumprod[999]
    exact = mu + sd * (x_T - abar.sqrt() * mu) / (abar * sd**2 + 1 - abar).sqrt()
    for steps in (5, 6, 10):
        e_ddim = (_solve(DDIMScheduler(s, steps), x0_fn, x_T) - exact).abs().max()
        e_dpm = (_solve(DPMSolverPlusPlusScheduler(s, steps), x0_fn, x_T) - exact).abs().max()
        assert e_dpm < 0.8 * e_ddim, (steps, float(e_dpm), float(e_ddim))
