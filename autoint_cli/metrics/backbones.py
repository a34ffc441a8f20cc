"""The AlexNet and VGG16 ``features`` layer stacks that LPIPS runs, defined as torchvision does.

LPIPS uses torchvision's ``alexnet().features`` or ``vgg16().features`` and nothing else of
torchvision. torchvision itself is not a dependency (its wheels pin one torch build each, and
resolving it beside a CPU torch pulls a CUDA one), so these are the same two layer stacks, copied
layer for layer from torchvision 0.29.1's ``models/alexnet.py`` and ``models/vgg.py``
(configuration "D", no batch norm), without weights: the ImageNet weights are loaded strictly
afterwards (see :mod:`autoint_cli.metrics.weights`).

Example::

    feats = alexnet_features()                 # nn.Sequential, 13 layers, random init
    sorted(feats.state_dict())[:2]             # ['0.bias', '0.weight']
"""

from __future__ import annotations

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
