"""The image metrics every evaluation reports, each one registered `Metric`.

A metric is a name, a heading with its direction, how many digits a table shows, a function of
one view (prediction and ground truth) and how its per-view values combine into one number per
scene. Every record, table, CSV and JSON file, the reproduce studies' means and the validation
during training iterate over `metrics()`, so registering one here is all it takes for it to
appear in all of them.

Example::

    register_metric(Metric("max_error", "max error ↓", False, 4,
                           lambda pred, gt, tools: float(np.abs(pred - gt).max())))
    score_images(pred, gt)                    # {"psnr": 31.2, "ssim": 0.95, "lpips": None,
                                              #  "max_error": 0.31}
    get_metric("psnr").aggregate([30.0, 32.0])  # 31.0
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .lpips_metric import LpipsModel
from .quality import PSNR_PROTOCOL, SSIM_PROTOCOL, psnr, ssim


@dataclass(frozen=True)
class ScoringTools:
    """What some metrics need beyond the two images, built once per evaluation: the LPIPS
    network, and ``lpips_text``: its protocol sentence, or why it is not computed (None)."""

    lpips: LpipsModel | None = None
    lpips_text: str = "LPIPS not computed"

    def notes(self) -> dict[str, str]:
        """Why a metric may be missing from a scene, by name (what `aggregate` records)."""
        return {"lpips": self.lpips_text if self.lpips is None else self.lpips.skip_note}


def mean_over_views(values: Sequence[float]) -> float:
    """The mean; ∞ when any view is ∞ (identical images), as the paper's tables."""
    return math.inf if any(math.isinf(x) for x in values) else math.fsum(values) / len(values)


def std_over_views(values: Sequence[float]) -> float | None:
    """The population std (ddof 0; 0 for one view); None where a value is infinite."""
    if not values or any(math.isinf(x) for x in values):
        return None
    mean = math.fsum(values) / len(values)
    return math.sqrt(math.fsum((x - mean) ** 2 for x in values) / len(values))


@dataclass(frozen=True)
class Metric:
    """One image metric.

    name: the key in every record, CSV column and JSON field ("psnr")
    header: the table heading with its direction ("PSNR ↑")
    higher_is_better: the direction the arrow shows
    digits: decimals in tables
    score: ``score(pred, gt, tools) -> float | None``; pred, gt [H, W, 3] float32 in [0, 1];
        None where the metric cannot be computed for this view (then the scene's value is None
        and its ``<name>_note`` says why)
    protocol: one sentence stating how it is computed (tables end with it)
    aggregate: the per-view values of one scene → the scene's value (default: the mean)
    note: why a value is missing, when ``score`` returns None without a more specific reason
    """

    name: str
    header: str
    higher_is_better: bool
    digits: int
    score: Callable[[np.ndarray, np.ndarray, ScoringTools], float | None]
    protocol: str = ""
    aggregate: Callable[[Sequence[float]], float] = mean_over_views
    note: str = field(default="", compare=False)

    @property
    def optional(self) -> bool:
        """Whether a view may lack this metric (its records then carry a ``<name>_note``)."""
        return bool(self.note)


def _lpips(pred, gt, tools: ScoringTools) -> float | None:
    return None if tools.lpips is None else tools.lpips(pred, gt)  # None: images too small


_REGISTRY: dict[str, Metric] = {}


def register_metric(metric: Metric) -> Metric:
    """Add ``metric`` after the ones registered before it (a name registered twice: the new
    one replaces the old in place)."""
    _REGISTRY[metric.name] = metric
    return metric


def unregister_metric(name: str) -> None:
    """Remove a registered metric (tests that register one for a while)."""
    _REGISTRY.pop(name, None)


def metrics() -> list[Metric]:
    """The registered metrics, in the order tables show them."""
    return list(_REGISTRY.values())


def metric_names() -> list[str]:
    return list(_REGISTRY)


def get_metric(name: str) -> Metric:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"metric {name!r}: not registered (have {', '.join(_REGISTRY)})") from None


def score_images(
    pred: np.ndarray,
    gt: np.ndarray,
    tools: ScoringTools | None = None,
    names: Sequence[str] | None = None,
) -> dict[str, float | None]:
    """Every registered metric (or those ``names``) of one view, by name.

    pred, gt: np.ndarray  # [H, W, 3] float32; pred is clipped to [0, 1] first
    """
    tools = tools or ScoringTools()
    pred = np.clip(pred, 0, 1)
    chosen = metrics() if names is None else [get_metric(n) for n in names]
    return {m.name: m.score(pred, gt, tools) for m in chosen}


# The paper's three, in its tables' order. LPIPS's protocol depends on the backbone chosen, so
# the evaluation's protocol states it (`lpips_protocol`).
register_metric(Metric("psnr", "PSNR ↑", True, 2, lambda p, g, _: psnr(p, g), PSNR_PROTOCOL))
register_metric(Metric("ssim", "SSIM ↑", True, 3, lambda p, g, _: ssim(p, g), SSIM_PROTOCOL))
register_metric(Metric("lpips", "LPIPS ↓", False, 3, _lpips, note="LPIPS unavailable"))
