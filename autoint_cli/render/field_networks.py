"""The integral networks of the AutoInt field and their fast inference paths.

Input of every network, per point: ``x`` [*, 13] = ``[t, o (3), d (3), ω (6)]``; the point
``o + t·d`` is encoded with a normalised positional encoding (10 bands → 63 features) and the
ray-orientation code ω with 4 bands (→ 54), as in the paper. Only ``t`` is integrated.

Two layouts:

- `FieldNetwork`: one MLP over ``[enc(x), enc(ω)]`` (the paper's; ω optional). Every output,
  density included, sees the view input.
- `ColourViewNetwork`: one trunk over ``enc(x)`` whose features give σ directly, and a colour
  head over ``[features, enc(ω)]`` (NeRF's layout): σ depends on the position alone, so wide
  sections cannot fit the training pixels by making density view-dependent.

Both run Φ at inference with ω's share of its first layer computed once per ray
(`phi_inference`), since ω is the same at every post of a ray.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..engine import (
    Activation,
    Concat,
    IntegralNetwork,
    Linear,
    PositionalEncoding,
    Product,
    Select,
    Sequential,
    Sum,
    mlp,
)
from ..engine.ops import linear_activation

IN_FEATURES = 13  # t, o, d, ω


def orientation_features(bands: int) -> int:
    """Width of the encoded 6-D ray-orientation code (0 without view input)."""
    return 6 * (1 + 2 * bands) if bands > 0 else 0


def _position(position_bands: int) -> Sequential:
    """``Sequential(point, encoding)``: x = o + t·d, then its positional encoding."""
    t, o, d = Select([0]), Select([1, 2, 3]), Select([4, 5, 6])
    return Sequential(Sum(o, Product(t, d)), PositionalEncoding(3, position_bands))


def _orientation(bands: int) -> Sequential:
    return Sequential(Select(list(range(7, 13))), PositionalEncoding(6, bands))


def _encoded_position_layer(position: Sequential, first: Linear, x: Tensor) -> Tensor:
    """``first``'s pre-activation on the encoded position, through the encoding's cheaper
    blocked layout (`PositionalEncoding.primal_blocked`); the encoded position must be the first
    columns of ``first``'s input. No bias."""
    point, encoding = position.blocks
    w = encoding.to_blocked(first.weight[:, : encoding.out_features])
    return linear_activation(encoding.primal_blocked(point.primal(x)), w, None, None)


class FieldNetwork(IntegralNetwork):
    """The paper's layout: ``[t, o, d, ω]`` [*, 13] → ``out_features``.

    ``body = Sequential(inputs, trunk)`` where ``inputs`` is the position branch, concatenated
    with the orientation branch when ``orientation_bands`` > 0, and ``trunk`` the MLP. The
    properties name these parts (the state-dict keys stay ``body.blocks.…``)."""

    def __init__(self, out_features: int, width: int, layers: int, activation: str,
                 position_bands: int, orientation_bands: int):  # fmt: skip
        inputs = _position(position_bands)
        features = inputs.blocks[1].out_features
        if orientation_bands > 0:
            inputs = Concat(inputs, _orientation(orientation_bands))
            features += orientation_features(orientation_bands)
        trunk = mlp(features, out_features, width, layers, activation)
        super().__init__(Sequential(inputs, trunk), IN_FEATURES)
        self.has_orientation = orientation_bands > 0

    @property
    def trunk(self) -> Sequential:
        """The MLP after the encodings (first block: the first Linear layer)."""
        return self.body.blocks[1]

    @property
    def position(self) -> Sequential:
        inputs = self.body.blocks[0]
        return inputs.branches[0] if self.has_orientation else inputs

    @property
    def orientation(self) -> Sequential | None:
        """The encoded ray-orientation code ω (None without view input)."""
        return self.body.blocks[0].branches[1] if self.has_orientation else None

    @property
    def orientation_flops(self) -> int:
        """FLOPs of ω's columns of the first layer for one point (0 without view input)."""
        first = self.trunk.blocks[0]
        return 2 * (first.in_features - self.position.blocks[1].out_features) * first.out_features

    def phi_inference(self, x: Tensor) -> Tensor:
        """Φ at ``x`` [n_rays, P, 13] (inference only), ω's share of the first layer,
        ``W_ω·enc(ω) + b``, once per ray. Equal to ``self(x)`` up to float rounding (the first
        layer's sums run in another order)."""
        if not self.has_orientation:
            return self(x)
        first, act = self.trunk.blocks[0], self.trunk.blocks[1]
        h = _encoded_position_layer(self.position, first, x)
        k = self.position.blocks[1].out_features
        omega = self.orientation.primal(x[:, 0])
        h += nn.functional.linear(omega, first.weight[:, k:], first.bias).unsqueeze(1)
        return self.trunk.primal(act.primal(h), start=2)

    def density_inference(self, x: Tensor) -> Tensor:
        """Φσ (the first output) at ``x`` [n_rays, P, 13] → [n_rays, P] (inference only)."""
        return self.phi_inference(x)[..., 0]


class ColourViewNetwork(IntegralNetwork):
    """NeRF's layout in one network: ``[t, o, d, ω]`` [*, 13] → ``[σ, r, g, b]``.

    ``body = Sequential(Sum(location, Sequential(orientation, view)), heads)``. ``location =
    Sequential(position, trunk…, to_heads)``: the trunk (``layers − 1`` Linear layers, each
    followed by the activation) maps the encoded position to ``width`` features h, ``to_heads``
    maps h to ``[σ, z]`` (z: width/2 − 1 features); ``view`` adds enc(ω)'s share to z only (its
    σ row is masked to zero; no bias); ``heads = Concat(Select σ, Sequential(Select z,
    activation, Linear → 3))``. σ never sees ω. (Summing the two shares instead of one Linear
    over ``[h, enc(ω)]`` keeps the matmuls at sizes the CPU runs fast, ω's share carries no
    derivative stream in training, and the trunk's last activation fuses with ``to_heads``.)"""

    def __init__(self, width: int, layers: int, activation: str, position_bands: int,
                 orientation_bands: int):  # fmt: skip
        if layers < 2 or orientation_bands < 1:
            raise ValueError("ColourViewNetwork needs layers ≥ 2 and orientation_bands ≥ 1")
        position = _position(position_bands)
        out = max(2, width // 2)  # σ and the colour head's features
        # the trunk and to_heads: an MLP of `layers` Linear layers from the encoded position
        trunk = mlp(position.blocks[1].out_features, out, width, layers, activation)
        location = Sequential(position, *trunk.blocks)
        omega = orientation_features(orientation_bands)
        act = {"w0": 30.0} if activation == "sine" else {}
        init = "siren" if activation == "sine" else "kaiming"
        mask = torch.ones(out, omega)
        mask[0] = 0  # σ reads h only
        view = Linear(omega, out, bias=False, init=init, mask=mask)
        colour = Sequential(Select(list(range(1, out))), Activation(activation, **act),
                            Linear(out - 1, 3, init=init))  # fmt: skip
        shares = Sum(location, Sequential(_orientation(orientation_bands), view))
        super().__init__(Sequential(shares, Concat(Select([0]), colour)), IN_FEATURES)
        self.has_orientation = True

    @property
    def _location(self) -> Sequential:
        return self.body.blocks[0].branches[0]

    @property
    def position(self) -> Sequential:
        return self._location.blocks[0]

    @property
    def to_heads(self) -> Linear:
        """h → ``[σ, z]``."""
        return self._location.blocks[-1]

    @property
    def orientation(self) -> Sequential:
        return self.body.blocks[0].branches[1].blocks[0]

    @property
    def view(self) -> Linear:
        """enc(ω) → its share of ``[σ, z]`` (σ's row masked to zero)."""
        return self.body.blocks[0].branches[1].blocks[1]

    @property
    def colour_head(self) -> Sequential:
        """``[σ, z] → [r, g, b]``: Select z, activation, Linear."""
        return self.body.blocks[1].branches[1]

    @property
    def orientation_flops(self) -> int:
        """FLOPs of ω's share for one point."""
        return 2 * self.view.in_features * self.view.out_features

    def _features(self, x: Tensor) -> Tensor:
        """h [n_rays, P, width]: the trunk's output, its first layer from the blocked encoding."""
        location = self._location
        first, act = location.blocks[1], location.blocks[2]
        h = _encoded_position_layer(self.position, first, x) + first.bias
        return location.primal(act.primal(h), start=3, stop=-1)

    def phi_inference(self, x: Tensor) -> Tensor:
        """Φ at ``x`` [n_rays, P, 13] (inference only): ω's share once per ray. Equal to
        ``self(x)`` up to float rounding."""
        z = self.to_heads.primal(self._features(x))
        z += self.view.primal(self.orientation.primal(x[:, 0])).unsqueeze(1)
        return torch.cat([z[..., :1], self.colour_head.primal(z)], -1)

    def density_inference(self, x: Tensor) -> Tensor:
        """Φσ at ``x`` [n_rays, P, 13] → [n_rays, P]: the trunk and σ's row only."""
        return self._features(x) @ self.to_heads.weight[0] + self.to_heads.bias[0]


def phi_inference(net: IntegralNetwork, x: Tensor) -> Tensor:
    """Φ of ``net`` at ``x`` [n_rays, P, 13] by its fastest inference path (a hand-built
    `IntegralNetwork` without one: its plain primal pass)."""
    fast = getattr(net, "phi_inference", None)
    return fast(x) if fast is not None else net(x)


def density_inference(net: IntegralNetwork, x: Tensor) -> Tensor:
    """Φσ (``net``'s first output) at ``x`` [n_rays, P, 13] → [n_rays, P], inference only."""
    fast = getattr(net, "density_inference", None)
    return fast(x) if fast is not None else net(x)[..., 0]
