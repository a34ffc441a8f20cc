"""Building blocks of an integral network Φ. Every block maps a `Jet` to a `Jet`.

A block evaluates the primal value and, when the jet carries derivative streams, their exact
partial derivatives (each block knows its own derivative rule). Blocks compose into any DAG
through `Sequential`, `Concat` (skip connections), `Sum` and `Product`; `Select` picks input
features, so conditioning inputs that are not integrated simply have no tangent streams.

Example — Φ(t; o, d) whose input is ``x = o + t·d`` (t integrated, o and d conditioning)::

    >>> t, o, d = Select([0]), Select([1, 2, 3]), Select([4, 5, 6])
    >>> phi = Sequential(Sum(o, Product(t, d)), PositionalEncoding(3, bands=4),
    ...                  Linear(27, 64), Activation("swish"), Linear(64, 1))
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .functions import Cosine, ElementwiseFunction, Sine, make_activation
from .jet import Jet, faa_di_bruno_terms, leibniz_terms, union_masks
from .ops import jet_act_linear, jet_elementwise, jet_linear, linear_activation


class Block(nn.Module):
    """Base class: ``forward(jet: Jet) -> Jet``, and ``primal(x) -> Tensor``, the integral-mode
    value alone on plain tensors (no stream bookkeeping: the inference path of Φ)."""

    def forward(self, jet: Jet) -> Jet:  # pragma: no cover - abstract
        raise NotImplementedError

    def primal(self, x: Tensor) -> Tensor:
        """``x`` [*batch, in] → [*batch, out]: the primal stream of ``forward``."""
        return self(Jet.constant(x)).primal


class Linear(Block):
    """``W x + b`` (weight [out, in]); derivative streams get ``W ẋ`` (no bias).

    ``compiled_kernels``: the activation fused before it (`after_activation`) runs torch.compile
    kernels (`ops.set_compiled_kernels`).

    ``init``: ``kaiming`` (normal, fan-in, ReLU gain: the official AutoInt Swish init),
    ``siren`` / ``siren_first`` (SIREN uniform bounds for a following `Sine` of frequency w0),
    ``torch`` (nn.Linear's default).

    ``mask`` [out, in] of 0/1: the weights where it is 0 are held at zero (the layer computes
    with ``weight · mask``, so they get no gradient either): outputs that must not depend on
    some inputs.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        bias: bool = True,
        init: str = "kaiming",
        w0: float = 30.0,
        mask: Tensor | None = None,
    ):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.compiled_kernels = False
        self.weight = nn.Parameter(torch.empty(out_features, in_features))
        self.bias = nn.Parameter(torch.empty(out_features)) if bias else None
        if mask is not None and mask.shape != (out_features, in_features):
            raise ValueError(f"mask must be [{out_features}, {in_features}]")
        self.register_buffer("mask", None if mask is None else mask.float(), persistent=False)
        self.reset_parameters(init, w0)

    @property
    def effective_weight(self) -> Tensor:
        """The weight the layer computes with: ``weight · mask`` (``weight`` without a mask)."""
        return self.weight if self.mask is None else self.weight * self.mask

    def reset_parameters(self, init: str = "kaiming", w0: float = 30.0) -> None:
        n = self.in_features
        with torch.no_grad():
            if init == "kaiming":
                nn.init.kaiming_normal_(self.weight, nonlinearity="relu", mode="fan_in")
            elif init == "siren_first":
                self.weight.uniform_(-1 / n, 1 / n)
            elif init == "siren":
                bound = math.sqrt(6 / n) / w0
                self.weight.uniform_(-bound, bound)
            elif init == "torch":
                nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
            else:
                raise ValueError(f"unknown init {init!r}; use kaiming, siren, siren_first or torch")
            if self.bias is not None:
                self.bias.uniform_(-1 / math.sqrt(n), 1 / math.sqrt(n))
            if self.mask is not None:
                self.weight.mul_(self.mask)

    def forward(self, jet: Jet) -> Jet:
        if jet.features != self.in_features:
            raise ValueError(f"Linear expects {self.in_features} features, got {jet.features}")
        if jet.masks == (0,):
            out = nn.functional.linear(jet.primal, self.effective_weight, self.bias)
            return Jet(out.unsqueeze(0), (0,))
        return Jet(jet_linear(jet.data, self.effective_weight, self.bias), jet.masks)

    def primal(self, x: Tensor) -> Tensor:
        return nn.functional.linear(x, self.effective_weight, self.bias)

    def primal_then(self, fn: ElementwiseFunction, x: Tensor) -> Tensor:
        """``fn(self.primal(x))``, fused into the matmul where the backend can (see
        `ops.linear_activation`)."""
        return linear_activation(x, self.effective_weight, self.bias, fn)

    def after_activation(self, fn: ElementwiseFunction, jet: Jet) -> Jet:
        """``self(Activation(fn)(jet))`` in one op that keeps only ``jet`` for the backward."""
        if jet.masks == (0,):
            return self(map_elementwise(fn, jet))
        if jet.features != self.in_features:
            raise ValueError(f"Linear expects {self.in_features} features, got {jet.features}")
        masks = tuple(m for m, _ in faa_di_bruno_terms(jet.masks))
        w = self.effective_weight
        out = jet_act_linear(fn, jet.data, jet.masks, w, self.bias, self.compiled_kernels)
        return Jet(out, masks)

    def extra_repr(self) -> str:
        return f"{self.in_features}, {self.out_features}, bias={self.bias is not None}"


class Activation(Block):
    """An elementwise activation: a name from `functions.ACTIVATIONS` or an instance."""

    def __init__(self, fn: str | ElementwiseFunction, **kwargs):
        super().__init__()
        self.fn = make_activation(fn, **kwargs) if isinstance(fn, str) else fn
        self.compiled_kernels = False  # torch.compile kernels (`ops.set_compiled_kernels`)

    def forward(self, jet: Jet) -> Jet:
        return map_elementwise(self.fn, jet, self.compiled_kernels)

    def primal(self, x: Tensor) -> Tensor:
        return self.fn(x)

    def extra_repr(self) -> str:
        return repr(self.fn)


def map_elementwise(fn: ElementwiseFunction, jet: Jet, compiled: bool = False) -> Jet:
    if jet.masks == (0,):
        return Jet(fn(jet.primal).unsqueeze(0), (0,))
    out = jet_elementwise(fn, jet.data, jet.masks, compiled)
    return Jet(out, tuple(s for s, _ in faa_di_bruno_terms(jet.masks)))


def positional_encoding(
    x: Tensor,
    bands: int,
    normalize: bool = True,
    include_input: bool = True,
    interleave: bool = True,
) -> Tensor:
    """The encoding of `PositionalEncoding` on a plain tensor (no derivative streams).

    x: Tensor  # [..., d]
    Returns [..., d·(include_input + 2·bands)]: ``x`` (if ``include_input``), then
    ``sin(2^k x)``, ``cos(2^k x)`` (divided by ``2^k`` if ``normalize``) in NeRF's interleaved
    order ``sin f0 x, cos f0 x, sin f1 x, …`` — or, ``interleave=False``, all sines then all
    cosines (the order the sampling network and the NeRF baseline were trained with).

    >>> positional_encoding(torch.tensor([[0.5]]), bands=2, normalize=False)
    tensor([[0.5000, 0.4794, 0.8776, 0.8415, 0.5403]])
    """
    freqs = 2.0 ** torch.arange(bands, device=x.device, dtype=x.dtype)
    scaled = x.unsqueeze(-2) * freqs[:, None]  # [..., bands, d]
    return _arrange(
        x, torch.sin(scaled), torch.cos(scaled), freqs, normalize, include_input, interleave
    )


def _arrange(x, sin, cos, freqs, normalize: bool, include_input: bool, interleave: bool):
    """The encoding's layout, shared by the plain and the jet path: sin/cos [..., bands, d]."""
    parts = torch.stack([sin, cos], dim=-2 if interleave else -3)  # [..., bands, 2, d] or 2, bands
    if normalize:
        parts = parts / (freqs[:, None, None] if interleave else freqs[:, None])
    parts = parts.flatten(-3)
    return torch.cat([x, parts], dim=-1) if include_input else parts


class PositionalEncoding(Block):
    """``[x, sin(2^k x)/2^k, cos(2^k x)/2^k for k < bands]`` (``normalize=True``, the paper's
    grad-mode encoding, whose derivative ``cos(2^k x)·ẋ`` stays bounded) or without the ``/2^k``.

    Output features: ``in_features · (include_input + 2·bands)``; layout ``[x, sin f0 x,
    cos f0 x, sin f1 x, …]`` as in NeRF.
    """

    def __init__(
        self, in_features: int, bands: int, normalize: bool = True, include_input: bool = True
    ):
        super().__init__()
        self.in_features, self.bands = in_features, bands
        self.normalize, self.include_input = normalize, include_input
        # Frequencies are derived, not learned: kept out of the state_dict.
        self.register_buffer("freqs", 2.0 ** torch.arange(bands), persistent=False)

    @property
    def out_features(self) -> int:
        return self.in_features * (int(self.include_input) + 2 * self.bands)

    def forward(self, jet: Jet) -> Jet:
        f = self.freqs.to(jet.data.dtype)
        scaled = Jet(jet.data.unsqueeze(-2) * f[:, None], jet.masks)  # [s, *b, bands, d]
        unit = Sine(1.0)
        enc = [map_elementwise(unit, scaled), map_elementwise(Cosine(1.0), scaled)]
        masks = union_masks(*(e.masks for e in enc))
        sin, cos = (e.with_masks(masks).data for e in enc)  # [s, *b, bands, d]
        x = jet.with_masks(masks).data if self.include_input else None
        return Jet(_arrange(x, sin, cos, f, self.normalize, self.include_input, True), masks)

    def primal(self, x: Tensor) -> Tensor:  # the same operations as `forward` on stream 0
        f = self.freqs.to(x.dtype)
        scaled = x.unsqueeze(-2) * f[:, None]  # [*b, bands, d]
        parts = torch.stack([Sine(1.0)(scaled), Cosine(1.0)(scaled)], dim=-2)
        if self.normalize:
            parts = parts / f[:, None, None]
        parts = parts.flatten(-3)
        return torch.cat([x, parts], dim=-1) if self.include_input else parts

    def primal_blocked(self, x: Tensor) -> Tensor:
        """The encoding in a layout twice as fast to build: ``[x, sin(2^k x) for every k, cos(2^k
        x) for every k]`` without the ``/2^k`` — feed it to a Linear whose weight went through
        `to_blocked`. ``x`` [*batch, d] → [*batch, out_features]."""
        scaled = x.unsqueeze(-2) * self.freqs.to(x.dtype)[:, None]  # [*b, bands, d]
        parts = [torch.sin(scaled).flatten(-2), torch.cos(scaled).flatten(-2)]
        return torch.cat([x, *parts] if self.include_input else parts, dim=-1)

    def to_blocked(self, weight: Tensor) -> Tensor:
        """A weight [out, out_features] over `primal`'s layout → the same map over
        `primal_blocked`'s: columns reordered, ``/2^k`` folded in (exact: powers of two)."""
        d, bands = self.in_features, self.bands
        k = torch.arange(bands, device=weight.device)[:, None]
        j = torch.arange(d, device=weight.device)
        head = d if self.include_input else 0
        sin_cols = (head + 2 * d * k + j).flatten()  # where primal puts sin(2^k x_j)
        cols = torch.cat([torch.arange(head, device=weight.device), sin_cols, sin_cols + d])
        out = weight[:, cols]
        if self.normalize:
            scale = (2.0 ** -k.to(weight.dtype)).expand(bands, d).flatten().repeat(2)
            out[:, head:] *= scale
        return out

    def extra_repr(self) -> str:
        return f"{self.in_features}, bands={self.bands}, normalize={self.normalize}"


class Select(Block):
    """Pick input features by index. On a raw input jet the tangent streams of coordinates that
    are not picked are dropped, so conditioning inputs cost nothing in the derivative passes."""

    def __init__(self, indices: list[int]):
        super().__init__()
        self.indices = list(indices)
        self.register_buffer("index", torch.tensor(self.indices), persistent=False)

    def forward(self, jet: Jet) -> Jet:
        data = jet.data.index_select(-1, self.index.to(jet.data.device))
        if jet.onehot is None:
            return Jet(data, jet.masks)
        keep = [0] + [i + 1 for i, col in enumerate(jet.onehot) if col in self.indices]
        onehot = tuple(self.indices.index(jet.onehot[i - 1]) for i in keep[1:])
        return Jet(data[keep], tuple(jet.masks[i] for i in keep), onehot=onehot)

    def primal(self, x: Tensor) -> Tensor:
        i = self.indices
        if i == list(range(i[0], i[0] + len(i))):  # a contiguous range: a view, no copy
            return x[..., i[0] : i[0] + len(i)]
        return x.index_select(-1, self.index.to(x.device))

    def extra_repr(self) -> str:
        return str(self.indices)


class Identity(Block):
    def forward(self, jet: Jet) -> Jet:
        return jet

    def primal(self, x: Tensor) -> Tensor:
        return x


class Sequential(Block):
    """Blocks applied one after another."""

    def __init__(self, *blocks: Block):
        super().__init__()
        self.blocks = nn.ModuleList(blocks)

    def forward(self, jet: Jet) -> Jet:
        blocks, i = self.blocks, 0
        while i < len(blocks):
            block = blocks[i]
            following = blocks[i + 1] if i + 1 < len(blocks) else None
            if isinstance(block, Activation) and isinstance(following, Linear):
                jet = following.after_activation(block.fn, jet)  # fused: saves less memory
                i += 2
            else:
                jet = block(jet)
                i += 1
        return jet

    def primal(self, x: Tensor, start: int = 0, stop: int | None = None) -> Tensor:
        """``x`` through the blocks ``start`` to ``stop`` (exclusive; None: the last): a caller
        that evaluated the first blocks itself continues here, one that wants the features
        before the last blocks stops there."""
        blocks, i = self.blocks, start
        end = len(range(len(blocks))[:stop])  # slice rules: None is the end, −1 the last
        while i < end:
            block = blocks[i]
            following = blocks[i + 1] if i + 1 < end else None
            if isinstance(block, Linear) and isinstance(following, Activation):
                x = block.primal_then(following.fn, x)  # one pass over the output, not two
                i += 2
            else:
                x = block.primal(x)
                i += 1
        return x


class _Branches(Block):
    def __init__(self, *branches: Block):
        super().__init__()
        if len(branches) < 2:
            raise ValueError(f"{type(self).__name__} needs at least two branches")
        self.branches = nn.ModuleList(branches)

    def _aligned(self, jet: Jet) -> tuple[list[Jet], tuple[int, ...]]:
        outs = [b(jet) for b in self.branches]
        masks = union_masks(*(o.masks for o in outs))
        return outs, masks


class Concat(_Branches):
    """Every branch sees the same input; outputs are concatenated on features.
    ``Concat(Identity(), mlp)`` is a skip connection feeding the input to later layers."""

    def forward(self, jet: Jet) -> Jet:
        outs, masks = self._aligned(jet)
        return Jet(torch.cat([o.with_masks(masks).data for o in outs], dim=-1), masks)

    def primal(self, x: Tensor) -> Tensor:
        return torch.cat([b.primal(x) for b in self.branches], dim=-1)


class Sum(_Branches):
    """Elementwise sum of the branch outputs (broadcasting features)."""

    def forward(self, jet: Jet) -> Jet:
        outs, masks = self._aligned(jet)
        total = outs[0].with_masks(masks).data
        for o in outs[1:]:
            total = total + o.with_masks(masks).data
        return Jet(total, masks)

    def primal(self, x: Tensor) -> Tensor:
        outs = [b.primal(x) for b in self.branches]
        total = outs[0]
        for o in outs[1:]:
            total = total + o
        return total


class Product(_Branches):
    """Elementwise product of the branch outputs (broadcasting features); product rule on the
    derivative streams."""

    def forward(self, jet: Jet) -> Jet:
        outs = [b(jet) for b in self.branches]
        acc = outs[0]
        for o in outs[1:]:
            acc = _jet_product(acc, o)
        return acc

    def primal(self, x: Tensor) -> Tensor:
        outs = [b.primal(x) for b in self.branches]
        acc = outs[0]
        for o in outs[1:]:
            acc = acc * o
        return acc


def _jet_product(a: Jet, b: Jet) -> Jet:
    terms = leibniz_terms(a.masks, b.masks)
    ia = {m: i for i, m in enumerate(a.masks)}
    ib = {m: i for i, m in enumerate(b.masks)}
    rows = []
    for _, pairs in terms:
        acc = None
        for ta, tb in pairs:
            t = a.data[ia[ta]] * b.data[ib[tb]]
            acc = t if acc is None else acc + t
        rows.append(acc)
    return Jet(torch.stack(rows), tuple(s for s, _ in terms))


def mlp(
    in_features: int,
    out_features: int,
    width: int = 256,
    layers: int = 10,
    activation: str = "swish",
    skips: tuple[int, ...] = (),
    w0: float = 30.0,
    **act_kwargs,
) -> Sequential:
    """A fully connected network of ``layers`` Linear layers (activation between them, none after
    the last), as used by the paper (Blender: width 256, 10 layers, Swish).

    ``skips``: indices of Linear layers that also receive the network input (NeRF-style skip).
    Initialisation follows the activation: SIREN bounds for ``sine``, Kaiming for the rest.
    """
    if layers < 1:
        raise ValueError("mlp needs at least one layer")
    if activation == "sine":
        act_kwargs.setdefault("w0", w0)

    def init(i: int) -> str:
        if activation != "sine":
            return "kaiming"
        return "siren_first" if i == 0 else "siren"

    # A skip at layer s: Concat(<layers before s>, Identity()) feeds [h, x] to layer s.
    bounds = [0, *sorted(s for s in set(skips) if 0 < s < layers), layers]
    net: Block | None = None
    for start, end in zip(bounds[:-1], bounds[1:]):
        seq: list[Block] = [] if net is None else [Concat(net, Identity())]
        fin = in_features if net is None else width + in_features
        for i in range(start, end):
            fout = out_features if i == layers - 1 else width
            seq.append(Linear(fin, fout, init=init(i), w0=w0))
            if i < layers - 1:
                seq.append(Activation(activation, **act_kwargs))
            fin = fout
        net = Sequential(*seq)
    return net
