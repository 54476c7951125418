"""The Stage 1 denoiser's forward: the ControlNet branch held constant to autograd."""

import torch

from models.stage1.model import KeyJointDenoiser, Stage1Config


def _model() -> KeyJointDenoiser:
    torch.manual_seed(0)
    m = KeyJointDenoiser(Stage1Config(base=8, emb_dim=16, bps_points=16, bps_width=4))
    for z in [*m.control.zero, m.control.hint[-1]]:  # a trained branch is not zero
        torch.nn.init.normal_(z.weight, std=0.3)
    return m.eval()


def test_a_constant_branch_changes_the_gradient_not_the_estimate():
    m = _model()
    c = m.config.channels
    x = torch.randn(2, c, 16)
    known, mask = torch.randn(2, c, 16), (torch.rand(2, c, 16) < 0.1).float()
    shape, t = torch.randn(2, 10), torch.tensor([300, 700])
    hint = m.hint(torch.randn(2, 16, 3), torch.rand(2, 8, 16))
    v = torch.randn(2, c, 16)

    def grad(control_grad: bool) -> tuple[torch.Tensor, torch.Tensor]:
        var = x.clone().requires_grad_(True)
        x0 = m(var, t, known, mask, shape, hint, control_grad=control_grad)
        (g,) = torch.autograd.grad((x0 * v).sum(), var)
        return x0.detach(), g

    x0_full, g_full = grad(True)
    x0_const, g_const = grad(False)
    assert torch.equal(x0_full, x0_const)
    # the gradient through the base U-Net alone: the branch's residuals computed apart
    inp = torch.cat([x, known * mask, mask], dim=1)
    with torch.no_grad():
        control = m.control(inp, t, shape, hint)
    var = x.clone().requires_grad_(True)
    base = m.unet(torch.cat([var, known * mask, mask], dim=1), t, shape, control)
    (g_base,) = torch.autograd.grad((base * v).sum(), var)
    torch.testing.assert_close(g_const, g_base)
    assert not torch.allclose(g_const, g_full, atol=1e-4)
