"""LPIPS v0.1 (the ``lpips`` package) with ImageNet backbone weights loaded strictly, offline.

The model is ``lpips.LPIPS(net=..., pretrained=True, pnet_rand=True)``: lpips's own calibrated
linear layers (shipped inside the package), an untrained trunk, then the ImageNet trunk weights
from :func:`autoint_cli.evaluation.metrics.weights.find_backbone` loaded with ``strict=True``.
Inputs are [0, 1] images, scaled to [-1, 1] by lpips (``normalize=True``).

``lpips`` imports ``torchvision`` for the trunk's layer definitions only. Where torchvision cannot
be imported (the usual case here: the CPU build of torch has no matching torchvision build),
:func:`import_lpips` lends lpips autoint's copies of those definitions
(:mod:`autoint_cli.evaluation.metrics.backbones`) for the duration of the import.

Where no weights (or no lpips) can be had, :class:`LpipsUnavailable` says why; no number is ever
computed from a random or partial trunk.

Example::

    try:
        d = lpips_distance(pred, gt, net="alex")      # float, 0 for identical images
    except LpipsUnavailable as e:
        print(e)                                      # "LPIPS unavailable: ..."
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import io
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .quality import _pair
from .weights import NETS, WeightsError, find_backbone, spec

LPIPS_VERSION = "0.1"


class LpipsUnavailable(RuntimeError):
    """LPIPS cannot be computed here; ``str(e)`` is ``"LPIPS unavailable: <reason>"``."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"LPIPS unavailable: {reason}")


def lpips_protocol(net: str) -> str:
    """One line naming version, backbone and input scaling, e.g. for a table's protocol."""
    return (
        f"LPIPS v{LPIPS_VERSION} (lpips package), {spec(net).title} backbone, "
        "inputs scaled to [-1, 1]"
    )


@functools.lru_cache(maxsize=1)
def import_lpips():
    """Import ``lpips``; returns ``(module, note)`` where note says whose trunk definitions it uses.

    If ``import torchvision`` works, lpips uses it as usual. Otherwise a stand-in exposing only
    ``torchvision.models.alexnet`` / ``vgg16`` (layer stacks, no weights) is put in
    ``sys.modules`` while lpips is imported and removed right after, so nothing else sees it.
    """
    if importlib.util.find_spec("lpips") is None:
        raise LpipsUnavailable(
            "the lpips package is not installed (pip install --no-deps lpips==0.1.4)"
        )
    try:
        import torchvision

        reason = None
        note = f"torchvision {torchvision.__version__} layer definitions"
    except Exception as e:  # absent, or a build that does not match torch
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        note = "autoint's copy of torchvision's AlexNet/VGG16 layer definitions"
    if reason is None:
        import lpips

        return lpips, note

    from .backbones import torchvision_standin

    saved = {k: sys.modules[k] for k in list(sys.modules) if k.split(".")[0] == "torchvision"}
    stand_in = torchvision_standin()
    for k in saved:
        del sys.modules[k]
    sys.modules["torchvision"] = stand_in
    sys.modules["torchvision.models"] = stand_in.models
    try:
        import lpips
    except Exception as e:
        raise LpipsUnavailable(f"importing lpips failed ({type(e).__name__}: {e})") from None
    finally:
        for k in ("torchvision", "torchvision.models"):
            sys.modules.pop(k, None)
        sys.modules.update(saved)
    return lpips, f"{note} (torchvision not importable: {reason})"


@dataclass
class LpipsModel:
    """A ready LPIPS model and where its parts came from."""

    net: str
    model: object  # lpips.LPIPS, eval mode, on ``device``
    device: str
    backbone_source: str  # file the ImageNet trunk weights came from
    layers_source: str  # whose layer definitions the trunk uses

    @property
    def protocol(self) -> str:
        return lpips_protocol(self.net)

    def __call__(self, pred, gt) -> float:
        """LPIPS distance of two [0, 1] images.

        pred, gt: np.ndarray  # [H, W, 3] in [0, 1] (uint8 also accepted), same shape
        """
        import torch

        p, g = _pair(pred, gt)
        if p.ndim != 3 or p.shape[2] != 3:
            raise ValueError(f"LPIPS needs RGB images [H, W, 3], got {p.shape}")

        def tensor(a):
            return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)[None])).to(
                device=self.device, dtype=torch.float32
            )

        with torch.no_grad():
            d = self.model(tensor(p), tensor(g), normalize=True)
        return float(d.reshape(()).item())


def build_lpips(net: str = "alex", device: str = "cpu", cache: Path | None = None) -> LpipsModel:
    """Construct LPIPS v0.1 with the ImageNet trunk for ``net`` ("alex" or "vgg") loaded strictly.

    Raises LpipsUnavailable with the reason when lpips or the weights cannot be had.
    """
    import torch

    if net not in NETS:
        raise ValueError(f"LPIPS backbone {net!r}: use one of {', '.join(NETS)}")
    lp, layers_source = import_lpips()
    try:
        state, source = find_backbone(net, cache)
    except WeightsError as e:
        raise LpipsUnavailable(str(e)) from None
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        model = lp.LPIPS(net=net, version=LPIPS_VERSION, pretrained=True, pnet_rand=True)
    _check_linear_layers(model, lp, net)
    # lpips's trunk holds torchvision's features[i] as net.slice<k>.<i>: map "i.weight" onto it.
    trunk_keys = list(model.net.state_dict())
    mapped = {k: torch.from_numpy(state[k.split(".", 1)[1]]) for k in trunk_keys}
    unused = set(state) - {k.split(".", 1)[1] for k in trunk_keys}
    if unused:  # lpips drops nothing of the features it uses: a mismatch means a layout change
        raise LpipsUnavailable(f"{source}: keys {sorted(unused)} have no place in lpips's trunk")
    model.net.load_state_dict(mapped, strict=True)
    model.eval().requires_grad_(False).to(device)
    return LpipsModel(net, model, str(device), source, layers_source)


def _check_linear_layers(model, lp, net: str) -> None:
    """lpips loads its linear layers with strict=False: make sure every one was in its file."""
    import torch

    path = Path(lp.__file__).parent / "weights" / f"v{LPIPS_VERSION}" / f"{net}.pth"
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise LpipsUnavailable(f"{path}: unreadable lpips linear layers ({e})") from None
    # "lin<k>.*" (the same tensors also appear as "lins.<k>.*", which the file does not name)
    lin = {k: v for k, v in model.state_dict().items() if re.match(r"lin\d+\.", k)}
    missing = [k for k in lin if k not in saved or not torch.equal(saved[k], lin[k])]
    if not lin or missing:
        raise LpipsUnavailable(f"{path}: linear layers {missing or 'none'} not loaded")


@functools.lru_cache(maxsize=4)
def _cached_model(net: str, device: str, cache: str | None) -> LpipsModel:
    return build_lpips(net, device, Path(cache) if cache else None)


def lpips_distance(
    pred, gt, net: str = "alex", device: str = "cpu", cache: Path | None = None
) -> float:
    """LPIPS v0.1 distance of two [0, 1] RGB images (model built once per net/device/cache).

    pred, gt: np.ndarray  # [H, W, 3] in [0, 1]
    Raises LpipsUnavailable("LPIPS unavailable: <reason>") where it cannot be computed.
    """
    return _cached_model(net, str(device), str(cache) if cache else None)(pred, gt)
