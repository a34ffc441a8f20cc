"""The AlexNet and VGG16 ``features`` layer stacks that LPIPS runs, defined as torchvision does.

LPIPS (the ``lpips`` package) builds its trunk from ``torchvision.models.alexnet().features`` or
``torchvision.models.vgg16().features`` and nothing else of torchvision. The torchvision wheels that
install beside this project's CPU build of torch are CUDA builds that fail to import
(``operator torchvision::nms does not exist``), so :func:`torchvision_standin` offers the same two
layer stacks — copied layer for layer from torchvision 0.29.1's ``models/alexnet.py`` and
``models/vgg.py`` (configuration "D", no batch norm) — without any weights: the ImageNet weights
are loaded strictly afterwards (see :mod:`autoint_cli.evaluation.metrics.weights`).

Example::

    feats = alexnet_features()                 # nn.Sequential, 13 layers, random init
    sorted(feats.state_dict())[:2]             # ['0.bias', '0.weight']
"""

from __future__ import annotations

import types

import torch.nn as nn

# torchvision's vgg.py, cfgs["D"]: numbers are conv output channels, "M" a 2×2 max-pool.
VGG16_CFG: list[int | str] = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M"]
VGG16_CFG += [512, 512, 512, "M", 512, 512, 512, "M"]


def alexnet_features() -> nn.Sequential:
    """torchvision ``AlexNet().features``: 5 convolutions, input ``[B, 3, H, W]``."""
    return nn.Sequential(
        nn.Conv2d(3, 64, kernel_size=11, stride=4, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 192, kernel_size=5, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(192, 384, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(256, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
    )


def vgg16_features() -> nn.Sequential:
    """torchvision ``vgg16().features`` (``make_layers(cfgs["D"], batch_norm=False)``)."""
    layers: list[nn.Module] = []
    in_channels = 3
    for v in VGG16_CFG:
        if v == "M":
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            layers += [nn.Conv2d(in_channels, int(v), kernel_size=3, padding=1), nn.ReLU(True)]
            in_channels = int(v)
    return nn.Sequential(*layers)


FEATURES = {"alex": alexnet_features, "vgg": vgg16_features}


class _FeaturesOnly(nn.Module):
    """What ``lpips.pretrained_networks`` reads from a torchvision model: its ``features``."""

    def __init__(self, features: nn.Sequential):
        super().__init__()
        self.features = features


def _constructor(net: str):
    def build(pretrained: bool = False, weights=None, **kwargs) -> _FeaturesOnly:
        if pretrained or weights is not None or kwargs:
            raise RuntimeError(
                "autoint's torchvision stand-in builds untrained layer stacks only; construct "
                "lpips.LPIPS with pnet_rand=True and load the backbone weights afterwards"
            )
        return _FeaturesOnly(FEATURES[net]())

    build.__name__ = {"alex": "alexnet", "vgg": "vgg16"}[net]
    return build


def torchvision_standin() -> types.ModuleType:
    """A module object named ``torchvision`` whose ``models`` has ``alexnet`` and ``vgg16``.

    Only for importing ``lpips`` where torchvision cannot be imported; see
    :func:`autoint_cli.evaluation.metrics.lpips_metric.import_lpips`, which puts it in
    ``sys.modules`` for the duration of that import only.
    """
    tv = types.ModuleType("torchvision", "autoint stand-in: AlexNet/VGG16 `features` only")
    models = types.ModuleType("torchvision.models", "autoint stand-in")
    models.alexnet = _constructor("alex")
    models.vgg16 = _constructor("vgg")
    tv.models = models
    tv.__autoint_standin__ = True
    return tv
