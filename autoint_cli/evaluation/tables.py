"""Per-scene tables in the paper's layout, as Markdown, LaTeX and rich; optionally beside the paper.

Scenes are columns (the paper's order where it knows them), one row per method/N, a block each
for PSNR ↑, SSIM ↑, LPIPS ↓ and any other registered metric (`autoint_cli.metrics`), and a mean
column (over the columns shown; "—" where a row lacks a
scene). A cell of the user's rows reads "mean ± std" over that scene's views (the std where the
records know it); the mean column is the plain mean of the scene means. With
``compare_paper=True`` each of the user's rows whose label matches a published row ("AutoInt
N=8", "NeRF", ...) is followed by the published row and the difference (ours − paper), and the
other published rows follow. Every rendering ends with its protocol.

Example::

    protocol = EvalProtocol.blender(views=200, resolution="800×800", lpips_net="alex")
    tables = scene_tables(scene_metrics, compare_paper=True)
    print(to_markdown(tables, protocol))
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from importlib import resources

from ..metrics import get_metric, metric_names
from ..metrics.lpips_metric import lpips_protocol
from ..metrics.quality import PSNR_PROTOCOL, SSIM_PROTOCOL
from ..stamps import stamp_sentence
from .records import SceneMetrics, row_label

MISSING = "—"


@lru_cache(maxsize=1)
def paper_tables() -> dict:
    """The published rows shipped with autoint (``paper_tables.json``), with their ``source``."""
    text = resources.files(__package__).joinpath("paper_tables.json").read_text("utf-8")
    return json.loads(text)


def scene_key(name: str) -> str:
    """Case- and punctuation-free scene name: "T-Rex" and "trex" are the same scene."""
    return re.sub(r"[^a-z0-9]", "", name.lower())


def infer_dataset(scenes) -> str | None:
    """ "blender" or "llff" when every scene is one of that paper table's, else None."""
    keys = {scene_key(s) for s in scenes}
    for name, d in paper_tables()["datasets"].items():
        if keys and keys <= {scene_key(s) for s in d["scenes"]}:
            return name
    return None


@dataclass(frozen=True)
class EvalProtocol:
    """What every table states: split, views, resolution, background, SSIM and LPIPS definitions."""

    dataset: str  # "Blender", "LLFF", ...
    split: str  # "test"
    views: int | str  # 200, or "every 8th image"
    resolution: str  # "800×800"
    background: str  # "white"
    lpips: str  # lpips_protocol(net) or "LPIPS unavailable: <reason>"
    psnr: str = PSNR_PROTOCOL
    ssim: str = SSIM_PROTOCOL
    stamps: dict = field(default_factory=dict)  # what produced the table (autoint_cli.stamps)

    @classmethod
    def blender(
        cls, views: int = 200, resolution: str = "800×800", lpips_net: str = "alex"
    ) -> EvalProtocol:
        return cls("Blender", "test", views, resolution, "white", lpips_protocol(lpips_net))

    def summary(self) -> str:
        return (
            f"{self.dataset}, {self.split} split, {self.views} views, {self.resolution}, "
            f"{self.background} background"
        )

    def metric_text(self, metric: str) -> str:
        """How ``metric`` was computed: this protocol's own sentence for the paper's three,
        else the registered metric's ``protocol``."""
        own = {"psnr": self.psnr, "ssim": self.ssim, "lpips": self.lpips}
        return own.get(metric) or get_metric(metric).protocol or metric

    def lines(self) -> list[str]:
        out = [f"Protocol: {self.summary()}."]
        out += [f"{self.metric_text(m)}." for m in metric_names()]
        return out + ([stamp_sentence(self.stamps)] if self.stamps else [])

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Row:
    label: str
    values: dict[str, float | None]  # scene key -> value
    kind: str = "ours"  # "ours", "paper" or "diff"
    stds: dict[str, float | None] = field(default_factory=dict)  # scene key -> std over views


@dataclass
class MetricTable:
    metric: str  # a registered metric's name: "psnr", "ssim", "lpips", …
    scenes: list[str]  # display names, in column order
    keys: list[str]  # scene_key of each column
    rows: list[Row]
    notes: list[str] = field(default_factory=list)  # e.g. "LPIPS unavailable: ..."
    dataset: str | None = None  # the paper table compared with, if any

    def mean(self, row: Row) -> float | None:
        vals = [row.values.get(k) for k in self.keys]
        if not vals or any(v is None for v in vals):
            return None
        return math.inf if any(math.isinf(v) for v in vals) else math.fsum(vals) / len(vals)

    def cells(self, row: Row) -> list[float | None]:
        """The row's values in column order, then its mean (for a diff row: the means' diff)."""
        return [row.values.get(k) for k in self.keys] + [row.values.get("__mean__")]

    def texts(self, row: Row, latex: bool = False) -> list[str]:
        """`cells` formatted, each scene's "± std" after its value where it is known."""
        stds = [row.stds.get(k) for k in self.keys] + [None]
        return [
            format_cell(v, self.metric, row.kind == "diff", latex)
            + ("" if sd is None or v is None else _pm(sd, self.metric, latex))
            for v, sd in zip(self.cells(row), stds, strict=True)
        ]


def scene_tables(
    scenes: list[SceneMetrics], compare_paper: bool = False, dataset: str | None = None
) -> list[MetricTable]:
    """One MetricTable per registered metric (PSNR, SSIM, LPIPS, …) from per-scene records.

    ``dataset`` ("blender" / "llff") picks the paper table to compare with; inferred from the
    scene names when None.
    """
    paper = paper_tables()["datasets"]
    dataset = dataset or infer_dataset(s.scene for s in scenes)
    pd = paper.get(dataset) if dataset else None
    display = {scene_key(n): n for n in (pd["scenes"] if pd else [])}
    seen = list(dict.fromkeys(scene_key(s.scene) for s in scenes))
    for s in scenes:
        display.setdefault(scene_key(s.scene), s.scene)
    order = [scene_key(n) for n in (pd["scenes"] if pd else [])]
    keys = [k for k in order if k in seen] + [k for k in seen if k not in order]
    labels = list(dict.fromkeys(_sort_labels(scenes)))

    tables = []
    for metric in metric_names():
        rows, notes = [], []
        published = {}
        if compare_paper and pd:
            published = {
                label: {scene_key(sc): v for sc, v in vals.items()}
                for label, vals in pd["metrics"].get(metric, {}).items()
            }
        used = set()
        for label in labels:
            vals, stds = {}, {}
            for s in scenes:
                if s.label == label:
                    vals[scene_key(s.scene)] = getattr(s, metric)
                    stds[scene_key(s.scene)] = s.std(metric)
                    if getattr(s, metric) is None and s.notes.get(metric):
                        notes.append(s.notes[metric])
            rows.append(Row(label, vals, stds=stds))
            match = next((p for p in published if p.lower() == label.lower()), None)
            if match:
                used.add(match)
                rows.append(Row(f"{match} (paper)", published[match], "paper"))
                rows.append(Row("Δ vs paper", {}, "diff"))
        for p, vals in published.items():
            if p not in used:
                rows.append(Row(f"{p} (paper)", vals, "paper"))
        names = [display[k] for k in keys]
        table = MetricTable(metric, names, keys, rows, list(dict.fromkeys(notes)), dataset)
        for i, row in enumerate(table.rows):
            if row.kind != "diff":
                row.values["__mean__"] = table.mean(row)
            else:
                ours, theirs = table.rows[i - 2], table.rows[i - 1]
                row.values = {k: _diff(ours.values.get(k), theirs.values.get(k)) for k in keys}
                row.values["__mean__"] = _diff(
                    ours.values.get("__mean__"), theirs.values.get("__mean__")
                )
        tables.append(table)
    return tables


def _sort_labels(scenes: list[SceneMetrics]) -> list[str]:
    """Methods in first-seen order, each method's N ascending (None first)."""
    methods = list(dict.fromkeys(s.method for s in scenes))
    pairs = {(s.method, s.sections) for s in scenes}
    out = []
    for m in methods:
        ns = sorted((n for mm, n in pairs if mm == m), key=lambda n: (n is not None, n or 0))
        out += [row_label(m, n) for n in ns]
    return out


def _diff(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or math.isinf(a) or math.isinf(b):
        return None
    return a - b


# --------------------------------------------------------------------------- formatting


def format_cell(value: float | None, metric: str, diff: bool = False, latex: bool = False) -> str:
    """``25.10``, ``0.912``, ``+0.12`` / ``-0.99`` for differences, ∞, and "—" for missing."""
    if value is None:
        return "--" if latex else MISSING
    if math.isinf(value):
        return r"$\infty$" if latex else "∞"
    d = get_metric(metric).digits
    text = f"{value:+.{d}f}" if diff else f"{value:.{d}f}"
    return f"${text}$" if latex and diff else text


def _pm(std: float, metric: str, latex: bool) -> str:
    text = f"{std:.{get_metric(metric).digits}f}"
    return f" $\\pm$ {text}" if latex else f" ± {text}"


def _paper_lines(tables: list[MetricTable]) -> list[str]:
    if not tables or not any(r.kind == "paper" for t in tables for r in t.rows):
        return []
    p = paper_tables()["datasets"][tables[0].dataset]["protocol"]
    views = f"{p['views']} views, " if p["views"] else ""
    return [
        f"Paper rows: {p['split']} split, {views}{p['resolution']}, {p['background']} "
        f"background, LPIPS backbone {p['lpips_backbone']}; Δ = ours − paper. "
        f"Source: {paper_tables()['source']}"
    ]


def _notes(tables: list[MetricTable]) -> list[str]:
    return [n for t in tables for n in t.notes]


def to_markdown(tables: list[MetricTable], protocol: EvalProtocol) -> str:
    """The blocks as GitHub Markdown tables, then the notes and protocol lines."""
    out = []
    for t in tables:
        out.append("| " + " | ".join([get_metric(t.metric).header, *t.scenes, "mean"]) + " |")
        out.append("|" + "---|" * (len(t.scenes) + 2))
        for r in t.rows:
            out.append("| " + " | ".join([r.label, *t.texts(r)]) + " |")
        out.append("")
    out += [*_notes(tables), *protocol.lines(), *_paper_lines(tables)]
    return "\n".join(out).rstrip() + "\n"


_LATEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "↑": r"$\uparrow$",
    "↓": r"$\downarrow$",
    "×": r"$\times$",
    "σ": r"$\sigma$",
    "∞": r"$\infty$",
    "Δ": r"$\Delta$",
    "·": r"$\cdot$",
    "—": "--",
    "–": "--",
    "…": r"\ldots{}",
}


def latex_escape(text: str) -> str:
    """Escape LaTeX specials and spell the few symbols the tables use as math."""
    return "".join(_LATEX.get(c, c) for c in text)


def to_latex(tables: list[MetricTable], protocol: EvalProtocol) -> str:
    """One booktabs ``table`` with the three blocks; the protocol is its caption."""
    ncol = len(tables[0].scenes) + 1 if tables else 1
    out = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "c" * ncol + "}", r"\toprule"]
    for i, t in enumerate(tables):
        if i:
            out.append(r"\midrule")
        heading = [get_metric(t.metric).header, *t.scenes, "mean"]
        out.append(" & ".join(latex_escape(c) for c in heading))
        out[-1] += r" \\"
        out.append(r"\midrule")
        for r in t.rows:
            out.append(" & ".join([latex_escape(r.label), *t.texts(r, latex=True)]) + r" \\")
    out.append(r"\bottomrule")
    out.append(r"\end{tabular}")
    caption = " ".join([*_notes(tables), *protocol.lines(), *_paper_lines(tables)])
    out.append(r"\caption{" + latex_escape(caption) + "}")
    out.append(r"\end{table}")
    return "\n".join(out) + "\n"


def to_rich(tables: list[MetricTable], protocol: EvalProtocol) -> list:
    """One ``rich.table.Table`` per block, with the protocol summary and notes as its caption.

    Print :meth:`EvalProtocol.lines` after them for the full protocol (render_rich_text does).
    """
    from rich.table import Table

    out = []
    for t in tables:
        what = protocol.metric_text(t.metric)
        caption = "\n".join([*t.notes, f"{protocol.summary()}; {what.split(' (')[0]}"])
        rt = Table(title=get_metric(t.metric).header, caption=caption, caption_justify="left")
        rt.add_column("")
        for name in [*t.scenes, "mean"]:
            rt.add_column(name, justify="right")
        for r in t.rows:
            style = {"paper": "dim", "diff": "italic"}.get(r.kind)
            rt.add_row(r.label, *t.texts(r), style=style)
        out.append(rt)
    return out


def render_rich_text(tables: list[MetricTable], protocol: EvalProtocol, width: int = 120) -> str:
    """The rich tables as plain text (what the terminal shows, without colour)."""
    from rich.console import Console

    console = Console(width=width, record=True, color_system=None, file=_Null())
    print_rich(tables, protocol, console)
    return console.export_text()


def print_rich(tables: list[MetricTable], protocol: EvalProtocol, console=None) -> None:
    """Print the rich tables, then the full protocol and the paper's source, to ``console``."""
    from rich.console import Console

    console = console or Console()
    for rt in to_rich(tables, protocol):
        console.print(rt)
    for line in [*protocol.lines(), *_paper_lines(tables)]:
        console.print(line, highlight=False, soft_wrap=True)


class _Null:
    def write(self, _):
        return 0

    def flush(self):
        pass
