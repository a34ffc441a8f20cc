"""Elementwise functions with closed-form derivatives of any order the engine needs.

Each function ``f`` exposes ``f(z)`` and ``f.derivatives(z, order) -> [f, f', …, f^(order)]``,
computed from shared intermediates. Order 1 is what 1-D integration needs in the forward pass;
mixed partials over n coordinates need order n. Derivatives beyond those written out raise.

ReLU is available but a poor choice inside an integral network: its derivative is a step and its
second derivative is zero almost everywhere, so the grad network ∂Φ/∂x is piecewise constant and
cannot fit a smooth integrand (the paper notes this in its CT experiment).
"""

from __future__ import annotations

import torch
from torch import Tensor


class ElementwiseFunction:
    """Base class; subclasses implement ``__call__`` and ``derivatives``."""

    name = "function"
    max_order = 3

    def __call__(self, z: Tensor) -> Tensor:
        raise NotImplementedError

    def derivatives(self, z: Tensor, order: int) -> list[Tensor]:
        raise NotImplementedError

    def _check(self, order: int) -> None:
        if order > self.max_order:
            raise ValueError(
                f"{self.name}: derivatives up to order {self.max_order} are implemented, "
                f"{order} requested (integrate over at most {self.max_order} coordinates)"
            )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _sigmoid_derivatives(s: Tensor, order: int) -> list[Tensor]:
    """[σ, σ', σ'', σ'''] from s = σ(z), truncated to ``order``."""
    out = [s]
    if order >= 1:
        d1 = s * (1 - s)
        out.append(d1)
    if order >= 2:
        out.append(d1 * (1 - 2 * s))
    if order >= 3:
        out.append(d1 * (1 - 6 * d1))  # σ''' = σ'(1 − 6σ + 6σ²) = σ'(1 − 6σ')
    return out


class Sigmoid(ElementwiseFunction):
    name = "sigmoid"

    def __call__(self, z):
        return torch.sigmoid(z)

    def derivatives(self, z, order):
        self._check(order)
        return _sigmoid_derivatives(torch.sigmoid(z), order)


class Swish(ElementwiseFunction):
    """z·σ(z) (SiLU). f^(k) = k σ^(k−1) + z σ^(k)."""

    name = "swish"

    def __call__(self, z):
        return torch.nn.functional.silu(z)

    def derivatives(self, z, order):
        self._check(order)
        s = _sigmoid_derivatives(torch.sigmoid(z), order)
        return [z * s[0]] + [k * s[k - 1] + z * s[k] for k in range(1, order + 1)]

    # The 1-D jet hot path, written for few memory passes (eager mode runs one kernel per op):
    # with a = zσ, f' = σ + a(1 − σ) and f'' = σ(1 − σ)(2 + z − 2a).
    @staticmethod
    def jet1_forward(z: Tensor, out: Tensor) -> None:
        """out[0] = f(z0), out[1] = f'(z0)·z1 for z, out [2, ...]."""
        z0, z1 = z[0], z[1]
        s = torch.sigmoid(z0)
        torch.mul(z0, s, out=out[0])
        f1 = torch.addcmul(s, torch.rsub(s, 1), out[0])
        torch.mul(f1, z1, out=out[1])

    @staticmethod
    def jet1_backward(z: Tensor, g: Tensor, gz: Tensor, a: Tensor) -> None:
        """gz = vector-Jacobian product of `jet1_forward` with g; a = its output again."""
        z0, z1 = z[0], z[1]
        s = torch.sigmoid(z0)
        one_minus = torch.rsub(s, 1)
        torch.mul(z0, s, out=a[0])
        f1 = torch.addcmul(s, one_minus, a[0])
        torch.mul(f1, z1, out=a[1])
        f2 = torch.add(z0, a[0], alpha=-2).add_(2).mul_(s).mul_(one_minus)
        torch.mul(g[1], f1, out=gz[1])
        torch.addcmul(f2.mul_(z1).mul_(g[1]), g[0], f1, out=gz[0])


class Softplus(ElementwiseFunction):
    """log(1 + e^z); f' = σ(z)."""

    name = "softplus"

    def __call__(self, z):
        return torch.nn.functional.softplus(z)

    def derivatives(self, z, order):
        self._check(order)
        s = _sigmoid_derivatives(torch.sigmoid(z), max(order - 1, 0))
        return [torch.nn.functional.softplus(z)] + s[:order]


class Tanh(ElementwiseFunction):
    name = "tanh"

    def __call__(self, z):
        return torch.tanh(z)

    def derivatives(self, z, order):
        self._check(order)
        t = torch.tanh(z)
        out = [t]
        if order >= 1:
            d1 = 1 - t * t
            out.append(d1)
        if order >= 2:
            out.append(-2 * t * d1)
        if order >= 3:
            out.append(d1 * (6 * t * t - 2))
        return out


class Sine(ElementwiseFunction):
    """sin(w0·z), the SIREN activation. f^(k) = w0^k sin(w0 z + kπ/2)."""

    name = "sine"
    max_order = 8

    def __init__(self, w0: float = 30.0):
        self.w0 = float(w0)

    def __call__(self, z):
        return torch.sin(self.w0 * z)

    def derivatives(self, z, order):
        self._check(order)
        u = self.w0 * z
        s, c = torch.sin(u), torch.cos(u)
        cycle = [s, c, -s, -c]
        return [cycle[k % 4] * self.w0**k if k else s for k in range(order + 1)]

    def __repr__(self):
        return f"Sine(w0={self.w0})"


class Cosine(Sine):
    """cos(w0·z); used by the positional encoding."""

    name = "cosine"

    def __call__(self, z):
        return torch.cos(self.w0 * z)

    def derivatives(self, z, order):
        self._check(order)
        u = self.w0 * z
        s, c = torch.sin(u), torch.cos(u)
        cycle = [c, -s, -c, s]
        return [cycle[k % 4] * self.w0**k if k else c for k in range(order + 1)]


class ReLU(ElementwiseFunction):
    """max(z, 0). Its derivative is a step and higher ones are zero (see the module docstring)."""

    name = "relu"
    max_order = 8

    def __call__(self, z):
        return torch.relu(z)

    def derivatives(self, z, order):
        self._check(order)
        out = [torch.relu(z)]
        if order >= 1:
            out.append((z > 0).to(z.dtype))
        out += [torch.zeros_like(z)] * (order - 1)
        return out


ACTIVATIONS: dict[str, type[ElementwiseFunction]] = {
    "swish": Swish,
    "sine": Sine,
    "softplus": Softplus,
    "tanh": Tanh,
    "sigmoid": Sigmoid,
    "relu": ReLU,
}


def make_activation(name: str, **kwargs) -> ElementwiseFunction:
    """An activation by name: swish, sine, softplus, tanh, sigmoid or relu."""
    try:
        return ACTIVATIONS[name](**kwargs)
    except KeyError:
        raise ValueError(
            f"unknown activation {name!r}; choose one of {', '.join(ACTIVATIONS)}"
        ) from None
