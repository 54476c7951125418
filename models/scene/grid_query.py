"""The differentiable trilinear SDF query of `models.scene.grid.SdfGrid` (torch)."""

import torch
from torch.autograd.function import once_differentiable


class TrilinearSdf(torch.autograd.Function):
    @staticmethod
    def forward(ctx, p, flat, strides, offsets, shape_f, origin, inv_h, floor):
        dtype = p.dtype
        pf = p.detach().to(torch.float32)
        u = (pf - origin) * inv_h
        hi = shape_f - 1
        uc = torch.minimum(torch.clamp(u, min=0.0), hi)
        i0 = torch.minimum(uc.floor(), hi - 1)
        f = uc - i0
        base = (i0.long() * strides).sum(-1)
        # index_select of the flattened corner ids: 3-4x faster than advanced indexing here
        c = flat.index_select(0, (base[:, None] + offsets).reshape(-1)).view(-1, 8)
        c000, c001, c010, c011, c100, c101, c110, c111 = c.unbind(-1)
        fx, fy, fz = f.unbind(-1)
        gx, gy, gz = 1 - fx, 1 - fy, 1 - fz
        c00, c01 = c000 * gz + c001 * fz, c010 * gz + c011 * fz
        c10, c11 = c100 * gz + c101 * fz, c110 * gz + c111 * fz
        c0, c1 = c00 * gy + c01 * fy, c10 * gy + c11 * fy
        val = c0 * gx + c1 * fx
        need_grad = ctx.needs_input_grad[0]  # a metric's query (no grad) skips the gradient
        delta = (u - uc) / inv_h
        d_out = delta.norm(dim=-1)
        sign = torch.where(val >= 0, 1.0, -1.0)
        val = val + sign * d_out
        grad = None
        if need_grad:
            dz = ((c001 - c000) * gy + (c011 - c010) * fy) * gx + (
                (c101 - c100) * gy + (c111 - c110) * fy
            ) * fx
            grad = torch.stack([c1 - c0, (c01 - c00) * gx + (c11 - c10) * fx, dz], -1) * inv_h
            grad = grad.masked_fill(u != uc, 0.0)  # outside the grid: the distance's gradient
            grad = grad + (sign / d_out.clamp(min=1e-12))[:, None] * delta
        if floor is not None:  # open floor: at most the height above it, off the mesh
            x, y, z = pf.unbind(-1)
            plane = y - floor[0]
            off = (x < floor[1]) | (z < floor[2]) | (x > floor[3]) | (z > floor[4])
            use = off & (plane < val)
            val = torch.where(use, plane, val)
            if grad is not None:
                grad = torch.where(use[:, None], grad.new_tensor([0.0, 1.0, 0.0]), grad)
        if grad is not None:
            ctx.save_for_backward(grad.to(dtype))
        return val.to(dtype)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out):
        (grad,) = ctx.saved_tensors
        return grad_out[:, None] * grad, None, None, None, None, None, None, None
