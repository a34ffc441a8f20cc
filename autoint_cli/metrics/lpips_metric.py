"""LPIPS v0.1 (Zhang et al. 2018), computed as ``lpips.LPIPS(net=..., version="0.1")`` does.

Vocabulary:

- **trunk**: torchvision's AlexNet or VGG16 ``features`` layer stack
  (:mod:`autoint_cli.metrics.backbones`) with its ImageNet weights
  (:func:`autoint_cli.metrics.weights.find_backbone`, filled by ``autoint
  setup-metrics``), loaded strictly;
- **taps**: the five ReLU outputs LPIPS compares, given as the ``features`` index each slice ends
  before (AlexNet relu1..relu5, VGG16 relu1_2..relu5_3);
- **linear layers**: lpips's calibrated 1×1 convolutions ``lin0..lin4`` (``[1, C_k, 1, 1]``, no
  bias), shipped with autoint in ``lpips_weights/{alex,vgg}.pth`` (copied from lpips 0.1.4, BSD-2,
  see ``lpips_weights/LPIPS_LICENSE.txt``) and read with ``torch.load(weights_only=True)``.

The distance of two [0, 1] images x, y: scale to [-1, 1], apply lpips's ScalingLayer
(``(v - shift) / scale``), run the trunk on each, and at every tap k unit-normalise the channels,
take the squared difference, apply ``lin_k`` and average over pixels; LPIPS is the sum over taps.
The ``lpips`` package is not needed (it would pull torchvision, whose wheels do not go with every
torch build).

Where the trunk weights are missing, :class:`LpipsUnavailable` says why; no number is ever
computed from a random or partial trunk. Images smaller than the trunk's smallest input
(:data:`MIN_SIZE`) get no LPIPS (``None``) rather than a torch error.

Example::

    try:
        d = lpips_distance(pred, gt, net="alex")      # float, 0 for identical images
    except LpipsUnavailable as e:
        print(e)                                      # "LPIPS unavailable: ..."
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ..fileio import sha256_file
from .backbones import FEATURES
from .quality import _pair
from .weights import NETS, WeightsError, find_backbone, spec

LPIPS_VERSION = "0.1"

# lpips's ScalingLayer: ImageNet mean and std, expressed for inputs on [-1, 1].
SHIFT = (-0.030, -0.088, -0.188)
SCALE = (0.458, 0.448, 0.450)

# lpips.pretrained_networks: slice k ends before features[TAPS[net][k]].
TAPS = {"alex": (2, 5, 8, 10, 12), "vgg": (4, 9, 16, 23, 30)}
CHANNELS = {"alex": (64, 192, 384, 256, 256), "vgg": (64, 128, 256, 512, 512)}

# Smallest image side the trunk up to its last tap accepts: AlexNet's 11×11/4 convolution and two
# 3×3/2 max-pools leave 1 pixel at 31 px (0 at 30); VGG16's four 2×2 pools leave 1 at 16 px.
MIN_SIZE = {"alex": 31, "vgg": 16}

# The shipped linear layers, byte for byte lpips 0.1.4's lpips/weights/v0.1/<net>.pth.
LINEAR_SHA256 = {
    "alex": "df73285e35b22355a2df87cdb6b70b343713b667eddbda73e1977e0c860835c0",
    "vgg": "a78928a0af1e5f0fcb1f3b9e8f8c3a2a5a3de244d830ad5c1feddc79b8432868",
}

_EPS = 1e-10  # lpips.normalize_tensor's


class LpipsUnavailable(RuntimeError):
    """LPIPS cannot be computed here; ``str(e)`` is ``"LPIPS unavailable: <reason>"``."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"LPIPS unavailable: {reason}")


def lpips_protocol(net: str) -> str:
    """One line naming version, backbone and input scaling, e.g. for a table's protocol."""
    return (
        f"LPIPS v{LPIPS_VERSION} (lpips's linear layers), {spec(net).title} backbone, "
        "inputs scaled to [-1, 1]"
    )


def skip_note(net: str) -> str:
    """What a table says when the images were too small for ``net``'s trunk."""
    return f"LPIPS skipped: images under {MIN_SIZE[net]} px ({spec(net).title} needs more)"


def linear_layers_path(net: str) -> Path:
    """The shipped ``lpips_weights/<net>.pth`` (inside the installed package)."""
    spec(net)
    return Path(str(resources.files(__package__) / "lpips_weights" / f"{net}.pth"))


def load_linear_layers(net: str) -> list[torch.Tensor]:
    """The five 1×1 weights ``[1, C_k, 1, 1]`` of ``net``, checked against their pinned hash,
    keys and shapes (lpips itself loads them with ``strict=False``)."""
    path = linear_layers_path(net)
    if not path.is_file():
        raise LpipsUnavailable(f"{path}: missing (reinstall autoint)")
    if sha256_file(path) != LINEAR_SHA256[net]:
        raise LpipsUnavailable(f"{path}: sha256 differs from lpips 0.1.4's (reinstall autoint)")
    saved = torch.load(path, map_location="cpu", weights_only=True)
    want = {f"lin{k}.model.1.weight": (1, c, 1, 1) for k, c in enumerate(CHANNELS[net])}
    got = {k: tuple(v.shape) for k, v in saved.items()}
    if got != want:
        raise LpipsUnavailable(f"{path}: linear layers {got} (want {want})")
    return [saved[k].float() for k in want]


class LpipsNet(nn.Module):
    """LPIPS v0.1 as a module: ``forward(x, y)`` → ``[B]`` distances.

    x, y: torch.Tensor  # [B, 3, H, W] in [0, 1], H and W at least MIN_SIZE[net]
    trunk: ``features`` state_dict of ``net`` (``{"0.weight": ndarray, ...}``), loaded strictly
    """

    def __init__(self, net: str, trunk: dict[str, np.ndarray]):
        super().__init__()
        spec(net)
        self.net = net
        self.features = FEATURES[net]()
        self.features.load_state_dict({k: torch.from_numpy(v) for k, v in trunk.items()})
        for k, w in enumerate(load_linear_layers(net)):
            self.register_buffer(f"lin{k}", w)
        self.register_buffer("shift", torch.tensor(SHIFT).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor(SCALE).view(1, 3, 1, 1))
        self.eval().requires_grad_(False)

    def taps(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The five tap activations of a scaled input, unit-normalised over channels."""
        out, start = [], 0
        for end in TAPS[self.net]:
            for i in range(start, end):
                x = self.features[i](x)
            start = end
            out.append(x / (torch.sqrt(torch.sum(x**2, dim=1, keepdim=True)) + _EPS))
        return out

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        # Each image through the trunk on its own, as lpips does (batching them together may
        # pick other convolution kernels and change the last bits).
        fx = self.taps((2 * x - 1 - self.shift) / self.scale)
        fy = self.taps((2 * y - 1 - self.shift) / self.scale)
        total = 0
        for k, (a, b) in enumerate(zip(fx, fy, strict=True)):
            total = total + F.conv2d((a - b) ** 2, getattr(self, f"lin{k}")).mean([2, 3])
        return total.reshape(-1)


@dataclass
class LpipsModel:
    """A ready LPIPS model and where its parts came from."""

    net: str
    model: LpipsNet  # eval mode, on ``device``
    device: str
    backbone_source: str  # file the ImageNet trunk weights came from
    layers_source: str  # where the layer definitions and linear layers came from

    @property
    def protocol(self) -> str:
        return lpips_protocol(self.net)

    @property
    def skip_note(self) -> str:
        """The note for images this model skipped (see :func:`skip_note`)."""
        return skip_note(self.net)

    def __call__(self, pred, gt) -> float | None:
        """LPIPS distance of two [0, 1] images; None when they are under ``MIN_SIZE[net]``.

        pred, gt: np.ndarray  # [H, W, 3] in [0, 1] (uint8 also accepted), same shape
        """
        p, g = _pair(pred, gt)
        if p.ndim != 3 or p.shape[2] != 3:
            raise ValueError(f"LPIPS needs RGB images [H, W, 3], got {p.shape}")
        if min(p.shape[:2]) < MIN_SIZE[self.net]:
            return None

        def tensor(a):
            return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)[None])).to(
                device=self.device, dtype=torch.float32
            )

        with torch.no_grad():
            return float(self.model(tensor(p), tensor(g)).item())


def build_lpips(net: str = "alex", device: str = "cpu", cache: Path | None = None) -> LpipsModel:
    """LPIPS v0.1 with the ImageNet trunk for ``net`` ("alex" or "vgg") loaded strictly.

    Raises LpipsUnavailable with the reason when the weights cannot be had.
    """
    if net not in NETS:
        raise ValueError(f"LPIPS backbone {net!r}: use one of {', '.join(NETS)}")
    try:
        state, source = find_backbone(net, cache)
    except WeightsError as e:
        raise LpipsUnavailable(str(e)) from None
    model = LpipsNet(net, state).to(device)
    layers = f"autoint's {spec(net).title} layers, lpips {LPIPS_VERSION} linear layers"
    return LpipsModel(net, model, str(device), source, layers)


@functools.lru_cache(maxsize=4)
def _cached_model(net: str, device: str, cache: str | None) -> LpipsModel:
    return build_lpips(net, device, Path(cache) if cache else None)


def lpips_distance(
    pred, gt, net: str = "alex", device: str = "cpu", cache: Path | None = None
) -> float | None:
    """LPIPS v0.1 distance of two [0, 1] RGB images (model built once per net/device/cache).

    pred, gt: np.ndarray  # [H, W, 3] in [0, 1]
    Returns None for images under ``MIN_SIZE[net]``; raises LpipsUnavailable("LPIPS
    unavailable: <reason>") where it cannot be computed.
    """
    return _cached_model(net, str(device), str(cache) if cache else None)(pred, gt)
