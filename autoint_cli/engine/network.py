"""`IntegralNetwork`: one set of weights, two call modes.

- integral mode, ``net(x)``: Φ(x), the antiderivative network the user declared.
- grad mode, ``net.grad(x, dims)``: ∂Φ/∂x_i (one coordinate) or the mixed partial
  ∂ⁿΦ/∂x_{i1}…∂x_{in} (distinct coordinates, n ≥ 2), derived by forward-mode propagation of
  `Jet` streams through the same blocks: one primal pass plus the tangent passes, batched into
  the same matmuls. Training the grad network is plain backpropagation through that evaluation.

Example::

    >>> from autoint_cli.engine import IntegralNetwork, mlp
    >>> net = IntegralNetwork(mlp(1, 1, width=64, layers=4), in_features=1)
    >>> x = torch.linspace(-1, 2, 100)[:, None].requires_grad_()
    >>> f_hat = net.grad(x, dims=(0,))      # [100, 1], fit this to f(x)
    >>> F_hat = net(x)                      # [100, 1], an antiderivative of f_hat
    >>> (dF_dx,) = torch.autograd.grad(F_hat.sum(), x)  # the same derivative by autograd
    >>> torch.allclose(f_hat, dF_dx, atol=1e-6)
    True
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .blocks import Block
from .jet import Jet


class IntegralNetwork(nn.Module):
    """Wraps a block ``body`` mapping ``[*batch, in_features]`` to ``[*batch, out_features]``."""

    def __init__(self, body: Block, in_features: int):
        super().__init__()
        self.body = body
        self.in_features = in_features

    def _check(self, x: Tensor, dims: tuple[int, ...]) -> None:
        if x.shape[-1] != self.in_features:
            raise ValueError(f"expected inputs [..., {self.in_features}], got {tuple(x.shape)}")
        if len(set(dims)) != len(dims) or any(not 0 <= d < self.in_features for d in dims):
            raise ValueError(f"dims must be distinct input coordinates, got {dims}")

    def forward(self, x: Tensor) -> Tensor:
        """Φ(x): ``x`` [*batch, in_features] → [*batch, out_features]."""
        self._check(x, ())
        return self.body.primal(x)  # plain tensors: no jet bookkeeping in integral mode

    def jet(self, x: Tensor, dims: tuple[int, ...]) -> Jet:
        """Φ and all its non-zero partials over subsets of ``dims`` (see `Jet`)."""
        dims = tuple(dims)
        self._check(x, dims)
        return self.body(Jet.from_input(x, dims))

    def grad(self, x: Tensor, dims: tuple[int, ...] | int = (0,)) -> Tensor:
        """The grad network ∂^nΦ/∂x_{dims}: ``x`` [*batch, in_features] → [*batch, out_features].

        A partial that is identically zero (Φ linear in a coordinate, say) returns zeros.
        """
        dims = (dims,) if isinstance(dims, int) else tuple(dims)
        if not dims:
            raise ValueError("grad needs at least one coordinate in dims")
        out = self.jet(x, dims)
        top = out.stream((1 << len(dims)) - 1)
        return torch.zeros_like(out.primal) if top is None else top
