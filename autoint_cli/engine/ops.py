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

import warnings

import torch
from torch import Tensor, nn

from .functions import ElementwiseFunction, ReLU, Sigmoid, Swish, Tanh
from .jet import faa_di_bruno_terms


def _compute_dtype(x: Tensor) -> torch.dtype:
    dev = x.device.type
    if torch.is_autocast_enabled(dev):
        return torch.get_autocast_dtype(dev)
    return x.dtype


def _linear_forward(x, weight: Tensor, bias: Tensor | None) -> tuple[Tensor, Tensor]:
    """All streams of ``x`` times Wᵀ, bias on stream 0 only. ``x``: stacked [k, *batch, in]
    (one matmul over every stream) or a tuple of k streams [*batch, in] (one matmul each,
    written into the stacked output).

    Returns the output [k, *batch, out] and the weight in the compute dtype.
    """
    parts = x if isinstance(x, tuple) else None
    first = parts[0] if parts else x[0]
    k, fin, fout = len(parts) if parts else x.shape[0], first.shape[-1], weight.shape[0]
    dt = _compute_dtype(first)
    with torch.autocast(first.device.type, enabled=False):
        w = weight.to(dt)
        # The bias is added to stream 0 in place afterwards: cheaper than an addmm (which first
        # copies the broadcast bias into its output).
        if parts:
            out = torch.empty(k, first.numel() // fin, fout, dtype=dt, device=first.device)
            for i, part in enumerate(parts):
                torch.mm(part.to(dt).reshape(-1, fin), w.t(), out=out[i])
        else:
            flat = x.to(dt).contiguous().view(-1, fin)
            out = torch.mm(flat, w.t()).view(k, -1, fout)
        if bias is not None:
            out[0].add_(bias.to(dt))
    return out.view(k, *first.shape[:-1], fout), w


class _JetLinear(torch.autograd.Function):
    """All streams times Wᵀ in one matmul; the bias goes to the primal stream only."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        out, w = _linear_forward(x, weight, bias)
        xc = x.to(w.dtype).contiguous()
        ctx.save_for_backward(xc, w)
        ctx.meta = (x.dtype, weight.dtype, bias is not None, out[0].numel() // out.shape[-1])
        return out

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
    if masks == (0, 1):  # the 1-D hot path: (f(z), f'(z)·ż)
        f0, f1 = fn.derivatives(z[0], 1)
        return torch.stack((f0, f1 * z[1]))
    terms = faa_di_bruno_terms(masks)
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


def _lowp(z: Tensor) -> bool:
    return z.dtype in (torch.bfloat16, torch.float16)


def _jet1_forward(fn: ElementwiseFunction, z: Tensor) -> Tensor:
    """1-D jet ``z`` [2, ...] → ``(f(z0), f'(z0)·z1)`` [2, ...], computed in float32 or wider."""
    if hasattr(fn, "jet1_forward") and not _lowp(z):
        out = torch.empty_like(z)
        fn.jet1_forward(z, out)
        return out
    return torch.stack(_jet1_forward_apart(fn, z))


def _jet1_backward(fn: ElementwiseFunction, z: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
    """Vector-Jacobian product of `_jet1_forward` with ``g`` [2, ...], and its output again.

    ``∂L/∂z0 = g0 f' + g1 f'' z1``, ``∂L/∂z1 = g1 f'``.
    """
    if hasattr(fn, "jet1_backward") and not _lowp(z):
        gz, a = torch.empty_like(z), torch.empty_like(z)
        fn.jet1_backward(z, g.to(z.dtype), gz, a)
        return gz, a
    gz, a = _jet1_backward_apart(fn, z, g)
    return _stacked(gz), torch.stack(a)


# Fused kernels: torch.compile turns each of the `_apart` formulas below into one loop over memory
# (eager runs ~6-15 separate elementwise passes). Off by default: compiling costs seconds once
# per process, worth it for training, not for a quick test. Each block that maps a jet
# elementwise carries its own ``compiled_kernels`` flag (`set_compiled_kernels`), passed to the
# ops below as an argument.
_COMPILE_FAILED: list[str] = []  # torch.compile failed on this machine once: never try again


def set_compiled_kernels(module: nn.Module, enabled: bool) -> nn.Module:
    """Use torch.compile-fused elementwise jet kernels in every block of ``module`` that has
    the choice (a ``compiled_kernels`` attribute: `engine.blocks.Linear`, `Activation`);
    returns ``module``."""
    for m in module.modules():
        if hasattr(m, "compiled_kernels"):
            m.compiled_kernels = bool(enabled)
    return module


def _jet1_forward_apart(fn: ElementwiseFunction, z: Tensor) -> tuple[Tensor, Tensor]:
    """`_jet1_forward` with the two output streams as separate tensors."""
    zf = z.float() if _lowp(z) else z
    f0, f1 = fn.derivatives(zf[0], 1)
    return f0.to(z.dtype), (f1 * zf[1]).to(z.dtype)


def _jet1_backward_apart(fn: ElementwiseFunction, z: Tensor, g: Tensor):
    """`_jet1_backward` with the recomputed activation's streams apart: (gz, (a0, a1)); in
    bf16/fp16 gz apart too, (gz0, gz1) (stacking them afterwards is cheaper there)."""
    zf = z.float() if _lowp(z) else z
    gf = g.float() if _lowp(g) else g
    f0, f1, f2 = fn.derivatives(zf[0], 2)
    gz = ((gf[0] * f1 + gf[1] * f2 * zf[1]).to(z.dtype), (gf[1] * f1).to(z.dtype))
    return gz if _lowp(z) else torch.stack(gz), (f0.to(z.dtype), (f1 * zf[1]).to(z.dtype))


def _kernels(fn: ElementwiseFunction, compiled: bool):
    """(forward, backward) of the 1-D jet map of ``fn``: eager hot paths, or (``compiled``)
    compiled kernels whose activation streams come back apart (a tuple of tensors)."""
    if not compiled or _COMPILE_FAILED:
        return _jet1_forward, _jet1_backward
    compiled = getattr(fn, "_compiled_kernels", None)
    if compiled is None:
        # The plain formulas, not the eager hot paths: Inductor fuses pure functions well but
        # turns the hot paths' ``out=`` writes into extra copies; and every output stream its
        # own tensor, which Inductor writes 1.1–2.5× faster than a stacked one (measured on
        # [2, 8192, 256], fp32 and bf16); the matmuls read the streams apart.
        opts = {"dynamic": True}
        compiled = (
            _FallBack(torch.compile(_jet1_forward_apart, **opts), _jet1_forward),
            _FallBack(torch.compile(_jet1_backward_apart, **opts), _jet1_backward),
        )
        fn._compiled_kernels = compiled
    return compiled


class _FallBack:
    """A compiled kernel that, should compiling fail (e.g. no C++ compiler for Inductor on this
    machine), warns once, runs ``eager`` instead and makes every later call eager (compiling
    would fail again). Errors after its first successful call are the caller's and propagate."""

    def __init__(self, compiled, eager):
        self.compiled, self.eager, self.works = compiled, eager, False

    def __call__(self, *args):
        if self.works:
            return self.compiled(*args)
        if _COMPILE_FAILED:
            return self.eager(*args)
        try:
            out = self.compiled(*args)
        except Exception as e:  # noqa: BLE001 — any compile failure: fall back, keep training
            first = (str(e).strip().splitlines() or [""])[0][:200]
            warnings.warn(
                f"fused jet kernels unavailable (torch.compile failed: {type(e).__name__}: "
                f"{first}); using the eager kernels (train.fused_kernels: false)",
                stacklevel=2,
            )
            _COMPILE_FAILED.append(first)
            return self.eager(*args)
        self.works = True
        return out


def _stacked(streams) -> Tensor:
    return torch.stack(streams) if isinstance(streams, tuple) else streams


class _JetElementwise(torch.autograd.Function):
    """Elementwise map of a jet; saves the input streams and recomputes the formulas backward."""

    @staticmethod
    def forward(ctx, z: Tensor, fn: ElementwiseFunction, masks: tuple[int, ...], compiled: bool):
        ctx.fn, ctx.masks, ctx.compiled = fn, masks, compiled
        ctx.save_for_backward(z)
        with torch.autocast(z.device.type, enabled=False):
            if masks == (0, 1):
                return _stacked(_kernels(fn, compiled)[0](fn, z))
            zf = z.float() if _lowp(z) else z
            return elementwise_streams(fn, zf, masks).to(z.dtype)

    @staticmethod
    def backward(ctx, grad: Tensor):
        (z,) = ctx.saved_tensors
        return _elementwise_vjp(ctx.fn, ctx.masks, z, grad, ctx.compiled)[0], None, None, None


def _elementwise_vjp(fn, masks, z: Tensor, grad: Tensor, compiled: bool):
    """(∂L/∂z, f(z) jet: stacked, or a tuple of its streams) for the elementwise map of the
    jet ``(z, masks)``."""
    with torch.autocast(z.device.type, enabled=False):
        if masks == (0, 1):
            gz, a = _kernels(fn, compiled)[1](fn, z, grad)
            return _stacked(gz), a
        with torch.enable_grad():
            zf = z.detach().float() if _lowp(z) else z.detach()
            zf.requires_grad_(True)
            out = elementwise_streams(fn, zf, masks)
            (gz,) = torch.autograd.grad(out, zf, grad.to(out.dtype))
        return gz.to(z.dtype), out.detach().to(z.dtype)


class _JetActLinear(torch.autograd.Function):
    """``Linear(f(z))`` on jets, saving only the pre-activation streams ``z``.

    The activated streams are recomputed in the backward pass (needed for ∂L/∂W), together with
    the chain-rule factors, so a hidden layer keeps one stacked tensor alive instead of two.
    """

    @staticmethod
    def forward(ctx, z, weight, bias, fn: ElementwiseFunction, masks: tuple[int, ...], compiled):
        ctx.fn, ctx.masks, ctx.compiled = fn, masks, compiled
        with torch.autocast(z.device.type, enabled=False):
            if masks == (0, 1):
                a = _kernels(fn, compiled)[0](fn, z)
            else:
                zf = z.float() if _lowp(z) else z
                a = elementwise_streams(fn, zf, masks).to(z.dtype)
        out, w = _linear_forward(a, weight, bias)
        ctx.save_for_backward(z, w)
        ctx.meta = (weight.dtype, bias is not None)
        return out

    @staticmethod
    def backward(ctx, grad):
        z, w = ctx.saved_tensors
        w_dtype, has_bias = ctx.meta
        fout, fin = w.shape
        g = grad.to(w.dtype).reshape(grad.shape[0], -1, fout)
        ga = (g.view(-1, fout) @ w).view(grad.shape[0], *z.shape[1:])  # streams of f(z)
        gz, a = _elementwise_vjp(ctx.fn, ctx.masks, z, ga.to(z.dtype), ctx.compiled)
        if isinstance(a, tuple):  # Σ over streams of g_iᵀ a_i
            gw = torch.mm(g[0].t(), a[0].to(w.dtype).reshape(-1, fin))
            for g_i, a_i in zip(g[1:], a[1:], strict=True):
                gw.addmm_(g_i.t(), a_i.to(w.dtype).reshape(-1, fin))
        else:
            gw = g.view(-1, fout).t() @ a.to(w.dtype).reshape(-1, fin)
        gb = g[0].sum(0).to(w_dtype) if has_bias else None
        return gz, gw.to(w_dtype), gb, None, None, None


def _fused_kernel_available() -> bool:
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")


# oneDNN post-op names of the activations it can fuse (exact classes: a subclass may differ)
_FUSED = {Swish: "swish", ReLU: "relu", Sigmoid: "sigmoid", Tanh: "tanh"}
_FUSED_OK = _fused_kernel_available()


def linear_activation(
    x: Tensor, weight: Tensor, bias: Tensor | None, fn: ElementwiseFunction | None
) -> Tensor:
    """``fn(x Wᵀ + b)`` (``fn`` None: ``x Wᵀ + b``): ``x`` [*batch, in] → [*batch, out].

    Inference on CPU in float32 (no autograd graph wanted) uses oneDNN's matmul with the
    activation as a post-op, so the output is written once instead of read and written again
    by a separate activation pass; results match the unfused ops to float32 rounding. Anywhere
    else (autograd, float64, CUDA, autocast) it is the plain ``fn(linear(x))``.
    """
    attr = "none" if fn is None else _FUSED.get(type(fn))
    if (
        attr
        and _FUSED_OK
        and x.device.type == "cpu"
        and x.dtype == weight.dtype == torch.float32
        and not torch.is_autocast_enabled("cpu")
        and not (torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad))
    ):
        flat = x.reshape(-1, x.shape[-1])
        out = torch.ops.mkldnn._linear_pointwise(flat, weight.contiguous(), bias, attr, [], "")
        return out.view(*x.shape[:-1], weight.shape[0])
    out = nn.functional.linear(x, weight, bias)
    return out if fn is None else fn(out)


def jet_linear(data: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
    """``data`` [n_streams, *batch, in] → [n_streams, *batch, out]; bias on stream 0 only."""
    return _JetLinear.apply(data, weight, bias)


def jet_elementwise(
    fn: ElementwiseFunction, data: Tensor, masks: tuple[int, ...], compiled: bool = False
) -> Tensor:
    """``fn`` applied to the jet ``(data, masks)``; the output masks are those of
    ``faa_di_bruno_terms(masks)``. ``compiled``: torch.compile-fused kernels (1-D jets)."""
    return _JetElementwise.apply(data, fn, masks, compiled)


def jet_act_linear(
    fn: ElementwiseFunction,
    data: Tensor,
    masks: tuple[int, ...],
    weight: Tensor,
    bias: Tensor | None,
    compiled: bool = False,
) -> Tensor:
    """``Linear(fn(jet))`` fused so that only the pre-activation streams are saved;
    ``compiled``: torch.compile-fused activation kernels (1-D jets)."""
    return _JetActLinear.apply(data, weight, bias, fn, masks, compiled)
