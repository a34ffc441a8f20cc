"""Memory budgets: is a configured size one this machine could hold?

Sizes in the config (network widths and depths, encoding bands, rays per step, the built-in
scene's image size and views) are checked before anything is allocated: an estimate of the
bytes they need (``parameters × 4 bytes × 4``: weights, gradients and Adam's two moments; or
``elements × 4 bytes`` for images and ray batches) against this machine's physical memory.
The error says the estimate, e.g. ``field.width: 1000000000000 needs about 3.6 PB for the
weights; this machine has 24 GiB``. Estimates use Python integers (no overflow) and are
deliberately rough: the point is to refuse sizes that cannot fit at all, not to predict the
peak."""

from __future__ import annotations

import functools
import os

from .config import ConfigValueError

FLOAT32_MAX = 3.4028234663852886e38  # the largest finite float32: lrs beyond it overflow
#: bytes per trained parameter: the weight, its gradient and Adam's two moments (float32)
TRAINED_PARAM_BYTES = 16


@functools.lru_cache(maxsize=1)
def machine_bytes() -> int:
    """This machine's physical memory in bytes (a generous 1 TiB where it cannot be read)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def human(n: float) -> str:
    """``3.6 PB``, ``24 GiB``-style sizes (binary units, one decimal where it helps)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.0f} {unit}" if unit == "B" or n >= 100 else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.0f} EiB"


def require_fits(key: str, value, nbytes: int, what: str) -> None:
    """`ConfigValueError` on ``key`` when ``nbytes`` (for ``what``) exceed this machine."""
    have = machine_bytes()
    if nbytes > have:
        raise ConfigValueError(
            key, f"{value} needs about {human(nbytes)} for {what}; this machine has {human(have)}"
        )


def require_float32(key: str, value: float) -> None:
    """Values that become float32 tensors (learning rates) must stay finite there."""
    if not abs(value) <= FLOAT32_MAX:
        raise ConfigValueError(key, f"{value:g} is beyond float32's range (≤ {FLOAT32_MAX:.3g})")


def mlp_params(inputs: int, width: int, layers: int, outputs: int) -> int:
    """Parameters of an MLP of ``layers`` Linear layers of ``width`` (weights and biases)."""
    if layers <= 1:
        return (inputs + 1) * outputs
    return (inputs + 1) * width + (layers - 2) * (width + 1) * width + (width + 1) * outputs


def require_model_fits(section: object, sizes: dict[str, int], params: int) -> None:
    """Refuse a model of ``params`` trained parameters that cannot fit, blaming the key of
    ``sizes`` ({key: default}) furthest above its default."""
    nbytes = params * TRAINED_PARAM_BYTES
    if nbytes <= machine_bytes():
        return
    key = max(sizes, key=lambda k: getattr(section, k) / max(sizes[k], 1))
    require_fits(key, getattr(section, key), nbytes, "the weights")
