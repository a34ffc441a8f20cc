"""The automatic-integration engine. It knows nothing of rays or images.

Declare an integral network Φ from `blocks`, wrap it in `IntegralNetwork`, fit its grad network
(``net.grad(x, dims)``) to an integrand, then evaluate definite integrals from Φ at the bounds
(`definite_integral`).
"""

from .blocks import (
    Activation,
    Block,
    Concat,
    Identity,
    Linear,
    PositionalEncoding,
    Product,
    Select,
    Sequential,
    Sum,
    mlp,
    positional_encoding,
)
from .functions import ACTIVATIONS, ElementwiseFunction, make_activation
from .integrate import box_corners, definite_integral, evaluate
from .jet import Jet
from .network import IntegralNetwork

__all__ = [
    "ACTIVATIONS",
    "Activation",
    "Block",
    "Concat",
    "ElementwiseFunction",
    "Identity",
    "IntegralNetwork",
    "Jet",
    "Linear",
    "PositionalEncoding",
    "Product",
    "Select",
    "Sequential",
    "Sum",
    "positional_encoding",
    "box_corners",
    "definite_integral",
    "evaluate",
    "make_activation",
    "mlp",
]
