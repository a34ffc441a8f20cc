"""Jets: a value carried together with its partial derivatives.

Naming conventions used throughout the engine:

- ``dims``: the input coordinates being integrated over, ``n = len(dims)``.
- a *stream* is one partial derivative, indexed by a bitmask ``m`` over ``range(n)``: stream ``m``
  holds ``∂^|m| h / ∏_{i in m} ∂x_{dims[i]}``. Stream ``0`` is the primal value ``h`` itself.
- ``masks``: the sorted bitmasks of the streams that are present. Streams known to be zero
  (e.g. the tangent of a conditioning input, or a mixed partial of a linear function) are simply
  absent, so no arithmetic is spent on them.
- ``data``: all present streams stacked on a leading axis, ``[n_streams, *batch, features]``, so a
  Linear layer maps every stream with a single matmul.

Example::

    >>> x = torch.rand(5, 3)
    >>> j = Jet.from_input(x, dims=(0, 2))  # ∂/∂x0, ∂/∂x2 (and ∂²/∂x0∂x2 once non-zero)
    >>> j.masks, j.data.shape
    ((0, 1, 2), torch.Size([3, 5, 3]))
"""

from __future__ import annotations

from functools import cache

import torch
from torch import Tensor


class Jet:
    """A tensor and the present partial-derivative streams of it (see the module docstring)."""

    __slots__ = ("data", "masks", "onehot")

    def __init__(self, data: Tensor, masks: tuple[int, ...], onehot: tuple[int, ...] | None = None):
        self.data = data  # [n_streams, *batch, features]
        self.masks = masks  # bitmask of each stream; masks[0] == 0 is the primal
        # For jets that are still raw inputs: the single feature column where tangent stream i
        # (mask 1 << i) equals one. Lets `Select` drop tangents of conditioning inputs for free.
        self.onehot = onehot

    @staticmethod
    def from_input(x: Tensor, dims: tuple[int, ...]) -> Jet:
        """The jet of the raw input ``x`` [*batch, d_in] with respect to ``x[..., dims]``."""
        streams = [x]
        for i in dims:
            e = torch.zeros(x.shape[-1], dtype=x.dtype, device=x.device)
            e[i] = 1.0
            streams.append(e.expand_as(x))
        masks = tuple([0] + [1 << k for k in range(len(dims))])
        return Jet(torch.stack(streams), masks, onehot=tuple(dims))

    @staticmethod
    def constant(x: Tensor) -> Jet:
        """A jet with zero derivatives (primal only)."""
        return Jet(x.unsqueeze(0), (0,))

    @property
    def primal(self) -> Tensor:
        return self.data[0]

    @property
    def features(self) -> int:
        return self.data.shape[-1]

    def stream(self, mask: int) -> Tensor | None:
        """The stream for ``mask``, or ``None`` when it is structurally zero."""
        try:
            return self.data[self.masks.index(mask)]
        except ValueError:
            return None

    def with_masks(self, masks: tuple[int, ...]) -> Jet:
        """The same jet with streams for a superset ``masks`` of its own (new ones zero)."""
        if masks == self.masks:
            return self
        zero = torch.zeros_like(self.data[0])
        rows = [self.stream(m) for m in masks]
        return Jet(torch.stack([zero if r is None else r for r in rows]), masks)


def union_masks(*mask_sets: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(sorted(set().union(*mask_sets)))


def _set_partitions(mask: int):
    """All partitions of the bits of ``mask`` into non-empty blocks (as bitmasks)."""
    if mask == 0:
        yield ()
        return
    low = mask & -mask
    rest = mask ^ low
    sub = rest
    while True:  # every block containing the lowest bit: low | (submask of rest)
        block = low | sub
        for tail in _set_partitions(mask ^ block):
            yield (block, *tail)
        if sub == 0:
            break
        sub = (sub - 1) & rest


@cache
def faa_di_bruno_terms(masks: tuple[int, ...]) -> tuple[tuple[int, tuple], ...]:
    """Chain rule for an elementwise f applied to a jet with streams ``masks``.

    Multivariate Faà di Bruno: ``(f∘z)_S = Σ_{partitions π of S} f^{(|π|)}(z) ∏_{B∈π} z_B``.
    Returns ``((S, ((order, blocks), ...)), ...)`` for every output stream ``S`` that is not
    structurally zero; partitions using an absent input stream are dropped.
    """
    present = set(masks)
    full = 0
    for m in masks:
        full |= m
    out = []
    for s in range(full + 1):
        if s & ~full:
            continue
        if s == 0:
            out.append((0, ((0, ()),)))
            continue
        terms = tuple((len(p), p) for p in _set_partitions(s) if all(b in present for b in p))
        if terms:
            out.append((s, terms))
    return tuple(out)


@cache
def leibniz_terms(
    masks_a: tuple[int, ...], masks_b: tuple[int, ...]
) -> tuple[tuple[int, tuple], ...]:
    """Product rule for a*b: ``(ab)_S = Σ_{T ⊆ S} a_T b_{S∖T}``, over present streams only."""
    full = 0
    for m in masks_a + masks_b:
        full |= m
    out = []
    for s in range(full + 1):
        if s & ~full:
            continue
        pairs = tuple((t, s ^ t) for t in masks_a if t & s == t and (s ^ t) in masks_b)
        if pairs:
            out.append((s, pairs))
    return tuple(out)
