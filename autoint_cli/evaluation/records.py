"""Per-view and per-scene metric records, and their JSON / CSV files (written atomically).

A :class:`ViewMetrics` is one test view of one scene rendered by one method; :func:`aggregate`
averages them into one :class:`SceneMetrics` per (method, sections, scene), as the paper does
(PSNR, SSIM and LPIPS each averaged over the views), with the standard deviation over the views
beside each mean (``psnr_std``…: the population std, ddof 0; 0 for one view). PSNR ∞
(identical images) stays ∞ in the mean, its std is then missing, and ∞ is written as ``inf``
in both formats.

Example::

    views = [ViewMetrics("lego", "AutoInt", 8, "r_0", psnr=25.1, ssim=0.91, lpips=0.17)]
    scenes = aggregate(views)
    write_metrics_json(path, views=views, scenes=scenes, protocol=protocol.as_dict())
    write_csv(path.with_suffix(".csv"), scenes)
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from ..fileio import write_text


def row_label(method: str, sections: int | None) -> str:
    """The paper's row name: ``"AutoInt N=8"``, or the method alone when it has no sections."""
    return method if sections is None else f"{method} N={sections}"


@dataclass
class ViewMetrics:
    scene: str  # "lego"
    method: str  # "AutoInt", "NeRF"
    sections: int | None  # N of AutoInt; None for methods without
    view: str  # view id within the split, e.g. "r_0" or "8"
    psnr: float  # dB, may be inf
    ssim: float
    lpips: float | None  # None when LPIPS was unavailable

    @property
    def label(self) -> str:
        return row_label(self.method, self.sections)


@dataclass
class SceneMetrics:
    scene: str
    method: str
    sections: int | None
    views: int  # how many views the means are over
    psnr: float
    ssim: float
    lpips: float | None  # None when any view lacked LPIPS
    lpips_note: str = ""  # "LPIPS unavailable: <reason>" when lpips is None
    psnr_std: float | None = None  # std over the views (None: not known, or a mean of ∞)
    ssim_std: float | None = None
    lpips_std: float | None = None

    def std(self, metric: str) -> float | None:
        """The std over views of ``metric`` ("psnr", "ssim" or "lpips")."""
        return getattr(self, f"{metric}_std")

    @property
    def label(self) -> str:
        return row_label(self.method, self.sections)


def aggregate(views: Iterable[ViewMetrics], lpips_note: str = "") -> list[SceneMetrics]:
    """Mean over views per (method, sections, scene), in first-seen order.

    ``lpips_note`` is kept on scenes whose LPIPS is missing (e.g. the LpipsUnavailable message).
    """
    groups: dict[tuple, list[ViewMetrics]] = {}
    for v in views:
        groups.setdefault((v.method, v.sections, v.scene), []).append(v)
    out = []
    for (method, sections, scene), vs in groups.items():
        lp = [v.lpips for v in vs]
        has_lp = all(x is not None for x in lp)
        out.append(
            SceneMetrics(
                scene=scene,
                method=method,
                sections=sections,
                views=len(vs),
                psnr=_mean([v.psnr for v in vs]),
                ssim=_mean([v.ssim for v in vs]),
                lpips=_mean(lp) if has_lp else None,
                lpips_note="" if has_lp else (lpips_note or "LPIPS unavailable"),
                psnr_std=_std([v.psnr for v in vs]),
                ssim_std=_std([v.ssim for v in vs]),
                lpips_std=_std(lp) if has_lp else None,
            )
        )
    return out


def _mean(xs: Sequence[float]) -> float:
    return math.inf if any(math.isinf(x) for x in xs) else math.fsum(xs) / len(xs)


def _std(xs: Sequence[float]) -> float | None:
    """Population std (ddof 0); None where a value is infinite."""
    if not xs or any(math.isinf(x) for x in xs):
        return None
    mean = math.fsum(xs) / len(xs)
    return math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / len(xs))


# --------------------------------------------------------------------------- files


def _encode(x):
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
    return x


def _decode_float(x) -> float | None:
    if x is None or x == "":
        return None
    return float(x)  # float("inf") works for the strings written by _encode


def write_metrics_json(
    path: Path,
    *,
    views: Sequence[ViewMetrics] = (),
    scenes: Sequence[SceneMetrics] = (),
    protocol: dict | None = None,
) -> Path:
    """``{"protocol": ..., "scenes": [...], "views": [...]}``; non-finite floats as "inf"."""
    doc = {
        "protocol": protocol or {},
        "scenes": [{k: _encode(v) for k, v in asdict(s).items()} for s in scenes],
        "views": [{k: _encode(v) for k, v in asdict(v).items()} for v in views],
    }
    write_text(path, json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False))
    return Path(path)


def read_metrics_json(path: Path) -> tuple[list[ViewMetrics], list[SceneMetrics], dict]:
    """Inverse of `write_metrics_json`: (views, scenes, protocol)."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    return (
        [_record(ViewMetrics, d) for d in doc.get("views", [])],
        [_record(SceneMetrics, d) for d in doc.get("scenes", [])],
        doc.get("protocol", {}),
    )


def _record(cls, d: dict):
    kw = {}
    for f in fields(cls):
        x = d.get(f.name)
        if f.name in ("psnr", "ssim", "lpips") or f.name.endswith("_std"):
            x = _decode_float(x)
        elif f.name in ("sections", "views"):
            x = None if x in (None, "") else int(x)
        elif f.name in ("scene", "method", "view", "lpips_note"):
            x = "" if x is None else str(x)
        kw[f.name] = x
    return cls(**kw)


def write_csv(path: Path, records: Sequence[ViewMetrics] | Sequence[SceneMetrics]) -> Path:
    """One row per record, columns as the dataclass fields; None as empty, ∞ as "inf"."""
    if not records:
        raise ValueError("write_csv: no records")
    cls = type(records[0])
    names = [f.name for f in fields(cls)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for r in records:
        w.writerow({k: "" if v is None else _encode(v) for k, v in asdict(r).items()})
    write_text(path, buf.getvalue())
    return Path(path)


def read_csv(path: Path) -> list[ViewMetrics] | list[SceneMetrics]:
    """Inverse of write_csv; the header tells whether the rows are views or scenes."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return []
    cls = ViewMetrics if "view" in rows[0] else SceneMetrics
    return [_record(cls, r) for r in rows]
