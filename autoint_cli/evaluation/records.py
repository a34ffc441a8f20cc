"""Per-view and per-scene metric records, and their JSON / CSV files (written atomically).

A :class:`ViewMetrics` is one test view of one scene rendered by one method, with a value for
every registered metric (`autoint_cli.metrics`: PSNR, SSIM, LPIPS and any other registered);
:func:`aggregate` combines them into one :class:`SceneMetrics` per (method, sections, scene)
with each metric's own ``aggregate`` (the paper's: the mean over the views), with the standard
deviation over the views beside each (``psnr_std``…: the population std, ddof 0; 0 for one
view). PSNR ∞ (identical images) stays ∞ in the mean, its std is then missing, and ∞ is
written as ``inf`` in both formats. Files have a column (a JSON key) per registered metric.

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
from pathlib import Path

from ..fileio import write_text
from ..metrics import get_metric, metric_names, metrics, std_over_views
from ..metrics.registry import mean_over_views


def row_label(method: str, sections: int | None) -> str:
    """The paper's row name: ``"AutoInt N=8"``, or the method alone when it has no sections."""
    return method if sections is None else f"{method} N={sections}"


class ViewMetrics:
    """One test view of one scene rendered by one method: every registered metric's value
    (`autoint_cli.metrics.metrics`), by name in ``values`` and as attributes (``v.psnr``).

    Positional values follow the registry's order: ``ViewMetrics("lego", "AutoInt", 8, "r_0",
    25.1, 0.91, 0.17)`` is psnr, ssim, lpips; a metric not given is None."""

    def __init__(self, scene: str, method: str, sections: int | None, view: str, *values, **named):
        self.scene = scene  # "lego"
        self.method = method  # "AutoInt", "NeRF"
        self.sections = sections  # N of AutoInt; None for methods without
        self.view = view  # view id within the split, e.g. "r_0" or "8"
        self.values: dict[str, float | None] = {n: None for n in metric_names()}
        self.values.update(zip(metric_names(), values))
        self.values.update(named)

    def __getattr__(self, name: str):
        values = self.__dict__.get("values", {})
        if name in values:
            return values[name]
        raise AttributeError(f"ViewMetrics has no {name!r}")

    def __eq__(self, other) -> bool:
        return isinstance(other, ViewMetrics) and self.row() == other.row()

    def __repr__(self) -> str:
        return f"ViewMetrics({self.row()})"

    @property
    def label(self) -> str:
        return row_label(self.method, self.sections)

    def row(self) -> dict:
        """The record as one flat row: its keys, then each metric's value."""
        keys = {"scene": self.scene, "method": self.method, "sections": self.sections}
        return {**keys, "view": self.view, **_in_order(self.values)}


class SceneMetrics:
    """The views of one (method, sections, scene) combined by each metric's ``aggregate``,
    with the std over the views beside each (``psnr_std``…; None: not known, or a mean of ∞)
    and, for a metric some view lacked, the value None and why (``lpips_note``).

    Positional values follow the registry's order, as `ViewMetrics`; stds and notes by name
    (``psnr_std=0.4``, ``lpips_note="LPIPS unavailable: …"``)."""

    def __init__(self, scene: str, method: str, sections: int | None, views: int, *values, **named):
        self.scene, self.method, self.sections = scene, method, sections
        self.views = views  # how many views the values are over
        self.values: dict[str, float | None] = {n: None for n in metric_names()}
        self.values.update(zip(metric_names(), values))
        self.stds: dict[str, float | None] = {}
        self.notes: dict[str, str] = {}
        for key, x in named.items():
            if key.endswith("_std"):
                self.stds[key[: -len("_std")]] = x
            elif key.endswith("_note"):
                self.notes[key[: -len("_note")]] = x
            else:
                self.values[key] = x

    def __getattr__(self, name: str):
        d = self.__dict__
        if name in d.get("values", {}):
            return d["values"][name]
        if name.endswith("_std") and name[: -len("_std")] in d.get("values", {}):
            return d["stds"].get(name[: -len("_std")])
        if name.endswith("_note") and name[: -len("_note")] in d.get("values", {}):
            return d["notes"].get(name[: -len("_note")], "")
        raise AttributeError(f"SceneMetrics has no {name!r}")

    def __eq__(self, other) -> bool:
        return isinstance(other, SceneMetrics) and self.row() == other.row()

    def __repr__(self) -> str:
        return f"SceneMetrics({self.row()})"

    def std(self, metric: str) -> float | None:
        """The std over views of ``metric`` ("psnr", "ssim", "lpips", …)."""
        return self.stds.get(metric)

    @property
    def label(self) -> str:
        return row_label(self.method, self.sections)

    def row(self) -> dict:
        """One flat row: keys, values, the notes of metrics a view may lack, then the stds."""
        values = _in_order(self.values)
        notes = {
            f"{n}_note": self.notes.get(n, "")
            for n in values
            if n in self.notes or (n in _optional())
        }
        stds = {f"{n}_std": self.stds.get(n) for n in values}
        keys = {"scene": self.scene, "method": self.method, "sections": self.sections}
        return {**keys, "views": self.views, **values, **notes, **stds}


def _in_order(values: dict) -> dict:
    """The registered metrics first, in their order, then any other (read from a file)."""
    names = [n for n in metric_names() if n in values] + [n for n in values if n not in _names()]
    return {n: values[n] for n in names}


def _names() -> set[str]:
    return set(metric_names())


def _optional() -> set[str]:
    return {m.name for m in metrics() if m.optional}


def aggregate(
    views: Iterable[ViewMetrics], notes: dict[str, str] | None = None
) -> list[SceneMetrics]:
    """Each metric's ``aggregate`` over the views of each (method, sections, scene), in
    first-seen order.

    ``notes``: why a metric is missing, by name (e.g. ``{"lpips": LpipsUnavailable's message}``),
    kept on the scenes lacking it; else the metric's own ``note``.
    """
    notes = notes or {}
    groups: dict[tuple, list[ViewMetrics]] = {}
    for v in views:
        groups.setdefault((v.method, v.sections, v.scene), []).append(v)
    out = []
    for (method, sections, scene), vs in groups.items():
        named = {}
        for name in dict.fromkeys(n for v in vs for n in v.values):
            xs = [v.values.get(name) for v in vs]
            known = all(x is not None for x in xs)
            metric = get_metric(name) if name in _names() else None
            combine = metric.aggregate if metric else mean_over_views
            named[name] = combine(xs) if known else None
            named[f"{name}_std"] = std_over_views(xs) if known else None
            if not known:
                named[f"{name}_note"] = (
                    notes.get(name) or (metric.note if metric else "") or (f"{name} unavailable")
                )
        out.append(SceneMetrics(scene, method, sections, len(vs), **named))
    return out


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
        "scenes": [{k: _encode(v) for k, v in s.row().items()} for s in scenes],
        "views": [{k: _encode(v) for k, v in v.row().items()} for v in views],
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
    """A record from one JSON object or CSV row: its keys, then every other column a metric's
    value, std or note (a metric registered when the file was written need not be now)."""
    keys = ("scene", "method", "sections", "view" if cls is ViewMetrics else "views")
    scene, method = str(d.get("scene") or ""), str(d.get("method") or "")
    sections = None if d.get("sections") in (None, "") else int(d["sections"])
    last = d.get(keys[3])
    last = ("" if last is None else str(last)) if cls is ViewMetrics else int(last or 0)
    named = {}
    for k, x in d.items():
        if k in keys:
            continue
        named[k] = ("" if x is None else str(x)) if k.endswith("_note") else _decode_float(x)
    return cls(scene, method, sections, last, **named)


def write_csv(path: Path, records: Sequence[ViewMetrics] | Sequence[SceneMetrics]) -> Path:
    """One row per record, a column per key and metric (`ViewMetrics.row`); None as empty,
    ∞ as "inf"."""
    if not records:
        raise ValueError("write_csv: no records")
    rows = [r.row() for r in records]
    names = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n", restval="")
    w.writeheader()
    for row in rows:
        w.writerow({k: "" if v is None else _encode(v) for k, v in row.items()})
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
