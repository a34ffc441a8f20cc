"""Jet operations as memory-lean autograd Functions.

Why custom Functions: differentiating the grad network ∂Φ/∂x with plain autograd stores every
intermediate of the derivative formulas (σ, σ', products…) for the backward pass. Here a Linear
saves only its input streams and an elementwise map saves only its pre-activation streams; the
elementwise backward recomputes its cheap formulas from those. Per hidden layer that is two
stacked tensors, the minimum backpropagation through both streams needs.

Mixed precision: under ``torch.autocast`` the matmuls run in the autocast dtype (e.g. bf16 on CPU
matrix units) and the elementwise derivative formulas in float32.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .functions import ElementwiseFunction
from .jet import faa_di_bruno_terms


def _compute_dtype(x: Tensor) -> torch.dtype:
    dev = x.device.type
    if torch.is_autocast_enabled(dev):
        return torch.get_autocast_dtype(dev)
    return x.dtype


class _JetLinear(torch.autograd.Function):
    """All streams times Wᵀ in one matmul; the bias goes to the primal stream only."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        k, fin, fout = x.shape[0], x.shape[-1], weight.shape[0]
        dt = _compute_dtype(x)
        with torch.autocast(x.device.type, enabled=False):
            xc = x.to(dt).contiguous()
            w = weight.to(dt)
            flat = xc.view(k, -1, fin)
            rows = flat.shape[1]
            out = torch.empty(k, rows, fout, dtype=dt, device=x.device)
            if bias is None:
                torch.mm(flat.view(-1, fin), w.t(), out=out.view(-1, fout))
            else:
                torch.addmm(bias.to(dt), flat[0], w.t(), out=out[0])
                if k > 1:
                    torch.mm(flat[1:].reshape(-1, fin), w.t(), out=out[1:].view(-1, fout))
        ctx.save_for_backward(xc, w)
        ctx.meta = (x.dtype, weight.dtype, bias is not None, rows)
        return out.view(*x.shape[:-1], fout)

    @staticmethod
    def backward(ctx, grad: Tensor):
        xc, w = ctx.saved_tensors
        x_dtype, w_dtype, has_bias, rows = ctx.meta
        fin, fout = w.shape[1], w.shape[0]
        g = grad.to(w.dtype).reshape(-1, fout)
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            gx = (g @ w).view(xc.shape).to(x_dtype)
        if ctx.needs_input_grad[1]:
            gw = (g.t() @ xc.view(-1, fin)).to(w_dtype)
        if has_bias and ctx.needs_input_grad[2]:
            gb = g[:rows].sum(0).to(w_dtype)
        return gx, gw, gb


def elementwise_streams(fn: ElementwiseFunction, z: Tensor, masks: tuple[int, ...]) -> Tensor:
    """Apply ``fn`` to the jet ``(z, masks)`` by Faà di Bruno (plain tensor ops, autograd-able)."""
    terms = faa_di_bruno_terms(masks)
    if masks == (0, 1):  # the 1-D hot path: (f(z), f'(z)·ż)
        f0, f1 = fn.derivatives(z[0], 1)
        return torch.stack((f0, f1 * z[1]))
    order = max(k for _, ts in terms for k, _ in ts)
    d = fn.derivatives(z[0], order)
    index = {m: i for i, m in enumerate(masks)}
    outs = []
    for _, ts in terms:
        acc = None
        for k, blocks in ts:
            t = d[k]
            for b in blocks:
                t = t * z[index[b]]
            acc = t if acc is None else acc + t
        outs.append(acc)
    return torch.stack(outs)


class _JetElementwise(torch.autograd.Function):
    """Elementwise map of a jet; saves the input streams and recomputes the formulas backward."""

    @staticmethod
    def forward(ctx, z: Tensor, fn: ElementwiseFunction, masks: tuple[int, ...]) -> Tensor:
        ctx.fn, ctx.masks = fn, masks
        ctx.save_for_backward(z)
        with torch.autocast(z.device.type, enabled=False):
            zf = z.float() if z.dtype in (torch.bfloat16, torch.float16) else z
            return elementwise_streams(fn, zf, masks).to(z.dtype)

    @staticmethod
    def backward(ctx, grad: Tensor):
        (z,) = ctx.saved_tensors
        with torch.enable_grad(), torch.autocast(z.device.type, enabled=False):
            zf = z.detach().float() if z.dtype in (torch.bfloat16, torch.float16) else z.detach()
            zf.requires_grad_(True)
            out = elementwise_streams(ctx.fn, zf, ctx.masks)
            (gz,) = torch.autograd.grad(out, zf, grad.to(out.dtype))
        return gz.to(z.dtype), None, None


def jet_linear(data: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
    """``data`` [n_streams, *batch, in] → [n_streams, *batch, out]; bias on stream 0 only."""
    return _JetLinear.apply(data, weight, bias)


def jet_elementwise(fn: ElementwiseFunction, data: Tensor, masks: tuple[int, ...]) -> Tensor:
    """``fn`` applied to the jet ``(data, masks)``; the output masks are those of
    ``faa_di_bruno_terms(masks)``."""
    return _JetElementwise.apply(data, fn, masks)
