"""Definite integrals from an integral network by the fundamental theorem of calculus.

- 1-D (paper Eq. 2): ∫_a^b f = Φ(b) − Φ(a), two evaluations.
- 2-D (Eq. 5): four corners; n-D (Eq. 6): 2ⁿ corners, sign (−1)^(number of lower bounds taken).

Numerics: Φ(b) − Φ(a) cancels catastrophically when the interval is narrow relative to |Φ|:
in float32 the absolute error is about |Φ|·6e-8, so the *relative* error of a section of width w
grows like |Φ|/(w·|f|). Evaluate the bounds in float64 (``dtype=torch.float64``, which runs a
float64 copy of the parameters without touching the model) when sections are narrow, rays long,
or results are compared at tight tolerances. Mixed precision (bf16) is for training the grad
network only; never evaluate Φ at bounds in bf16/fp16.
"""

from __future__ import annotations

import itertools

import torch
from torch import Tensor, nn
from torch.func import functional_call


def evaluate(net: nn.Module, x: Tensor, dtype: torch.dtype | None = None) -> Tensor:
    """``net(x)``, optionally with parameters and input cast to ``dtype`` (e.g. float64).

    The model itself is not modified; gradients flow back to its parameters.
    """
    if dtype is None or dtype == x.dtype == next(net.parameters()).dtype:
        return net(x)
    params = {k: v.to(dtype) for k, v in net.named_parameters()}
    buffers = {k: v.to(dtype) if v.is_floating_point() else v for k, v in net.named_buffers()}
    with torch.autocast(x.device.type, enabled=False):
        return functional_call(net, {**params, **buffers}, (x.to(dtype),))


def box_corners(a: Tensor, b: Tensor, dims: tuple[int, ...]) -> tuple[Tensor, Tensor]:
    """The 2ⁿ corners of the boxes [a, b] over coordinates ``dims`` and their signs.

    a, b: [*batch, d_in] (coordinates outside ``dims`` are taken from ``a``)
    Returns corners [2ⁿ, *batch, d_in] and signs [2ⁿ].
    """
    corners, signs = [], []
    for choice in itertools.product((0, 1), repeat=len(dims)):
        c = a.clone()
        for d, hi in zip(dims, choice):
            if hi:
                c[..., d] = b[..., d]
        corners.append(c)
        signs.append((-1.0) ** (len(dims) - sum(choice)))
    return torch.stack(corners), torch.tensor(signs, dtype=a.dtype, device=a.device)


def definite_integral(
    net: nn.Module,
    a: Tensor,
    b: Tensor,
    dims: tuple[int, ...] | int = (0,),
    dtype: torch.dtype | None = None,
) -> Tensor:
    """∫ over the box [a, b] (coordinates ``dims``) of the grad network ∂ⁿΦ/∂x_dims.

    a, b: [*batch, d_in]; coordinates not in ``dims`` are conditioning inputs taken from ``a``.
    Returns [*batch, d_out]. One batched network call on the 2ⁿ corners.

    Example::

        >>> from autoint_cli.engine import IntegralNetwork, mlp
        >>> net = IntegralNetwork(mlp(2, 1, width=32, layers=3), in_features=2)
        >>> area = definite_integral(net, torch.tensor([[0., 0.]]), torch.tensor([[1., 2.]]),
        ...                          dims=(0, 1))  # ∫_0^1 ∫_0^2 ∂²Φ/∂x∂y dy dx
        >>> phi = net(torch.tensor([[1., 2.], [0., 2.], [1., 0.], [0., 0.]]))  # the corners
        >>> torch.allclose(area, phi[0] - phi[1] - phi[2] + phi[3], atol=1e-6)
        True
    """
    dims = (dims,) if isinstance(dims, int) else tuple(dims)
    if a.shape != b.shape:
        raise ValueError(
            f"bounds must have the same shape, got {tuple(a.shape)} and {tuple(b.shape)}"
        )
    corners, signs = box_corners(a, b, dims)
    values = evaluate(net, corners, dtype)  # [2ⁿ, *batch, d_out]
    signs = signs.to(values.dtype).view(-1, *([1] * (values.dim() - 1)))
    return (signs * values).sum(0)
