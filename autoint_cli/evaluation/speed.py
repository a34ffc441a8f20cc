"""Speed against error (the paper's Figure 6 / "10× faster" claim): CSV, Markdown, a PNG plot with
the Pareto front, and the GFLOP/s of a plain matmul for "how close to the machine's limit".

A :class:`SpeedPoint` is one configuration (method, N, sampler on/off) with its test PSNR and its
measured cost. The Pareto front holds the points no other point beats on both axes (at most the
time, at least the PSNR, better in one).

Example::

    pts = [SpeedPoint("AutoInt", 8, True, 23.9, 310.0, 16, 2.1e6), SpeedPoint("NeRF", None, None,
           26.9, 4100.0, 192, 1.2e8)]
    write_speed_csv(out / "speed.csv", pts)
    plot_speed(pts, out / "speed.png", title="Lego, 800×800, CPU")
    matmul_gflops(65536, 256, 256, device="cpu")   # MatmulThroughput(gflops=..., ...)
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from ..device import synchronize
from ..fileio import save_figure, write_text
from .records import row_label

#: colours and markers for the series the shared style has no entry for, in order
EXTRA_STYLES = [
    {"color": c, "marker": m}
    for c, m in zip(
        ("tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink"),
        ("s", "o", "D", "^", "v", "P", "X"),
        strict=True,
    )
]


@dataclass
class SpeedPoint:
    method: str  # "AutoInt", "NeRF"
    sections: int | None  # N; None for NeRF
    sampler: bool | None  # sampling network on/off; None where it does not apply
    psnr: float  # dB over the test views
    ms_per_frame: float  # after warm-up, device synchronised
    evals_per_ray: float  # network evaluations per ray
    flops_per_ray: float  # matmul FLOPs per ray of the evaluations actually made

    @property
    def label(self) -> str:
        base = row_label(self.method, self.sections)
        return (
            base if self.sampler is None else f"{base}, sampler {'on' if self.sampler else 'off'}"
        )


def pareto_front(points: list[SpeedPoint]) -> list[int]:
    """Indices of the points not dominated in (less ms/frame, more PSNR), fastest first.

    >>> pareto_front([SpeedPoint("a", 2, False, 20.0, 10.0, 1, 1),
    ...               SpeedPoint("b", 4, False, 19.0, 20.0, 1, 1),
    ...               SpeedPoint("c", 8, False, 25.0, 40.0, 1, 1)])
    [0, 2]
    """

    def dominates(q: SpeedPoint, p: SpeedPoint) -> bool:
        return (
            q.ms_per_frame <= p.ms_per_frame
            and q.psnr >= p.psnr
            and (q.ms_per_frame < p.ms_per_frame or q.psnr > p.psnr)
        )

    front = [i for i, p in enumerate(points) if not any(dominates(q, p) for q in points)]
    return sorted(front, key=lambda i: (points[i].ms_per_frame, -points[i].psnr))


_BOOL = {"": None, "True": True, "False": False}


def write_speed_csv(path: Path, points: list[SpeedPoint]) -> Path:
    """One row per point plus a ``pareto`` column (1 on the front); written atomically."""
    front = set(pareto_front(points))
    names = [f.name for f in fields(SpeedPoint)] + ["pareto"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for i, p in enumerate(points):
        row = {k: "" if v is None else v for k, v in asdict(p).items()}
        w.writerow({**row, "pareto": int(i in front)})
    write_text(path, buf.getvalue())
    return Path(path)


def read_speed_csv(path: Path) -> list[SpeedPoint]:
    """Inverse of write_speed_csv (the pareto column is recomputed, not read)."""
    with open(path, encoding="utf-8", newline="") as f:
        return [
            SpeedPoint(
                method=r["method"],
                sections=int(r["sections"]) if r["sections"] else None,
                sampler=_BOOL[r["sampler"]],
                psnr=float(r["psnr"]),
                ms_per_frame=float(r["ms_per_frame"]),
                evals_per_ray=float(r["evals_per_ray"]),
                flops_per_ray=float(r["flops_per_ray"]),
            )
            for r in csv.DictReader(f)
        ]


def speed_markdown(points: list[SpeedPoint], protocol: str) -> str:
    """A Markdown table sorted by time, ★ marking the Pareto front, then the protocol line."""
    front = set(pareto_front(points))
    out = [
        "| method | N | sampler | PSNR ↑ | ms/frame ↓ | evals/ray | MFLOP/ray | Pareto |",
        "|---|---|---|---|---|---|---|---|",
    ]
    order = sorted(range(len(points)), key=lambda i: points[i].ms_per_frame)
    for i in order:
        p = points[i]
        sampler = "—" if p.sampler is None else ("on" if p.sampler else "off")
        out.append(
            f"| {p.method} | {'—' if p.sections is None else p.sections} | {sampler} "
            f"| {p.psnr:.2f} | {p.ms_per_frame:.1f} | {p.evals_per_ray:g} "
            f"| {p.flops_per_ray / 1e6:.3f} | {'★' if i in front else ''} |"
        )
    return "\n".join([*out, "", f"Protocol: {protocol}"]) + "\n"


def plot_speed(points: list[SpeedPoint], path: Path, title: str = "", protocol: str = "") -> Path:
    """PNG of PSNR against ms/frame (log x, plain-number ticks), one series per (method,
    sampler) in the shared colours of `plot_style`, the Pareto front as a dashed step line."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    # after the Agg backend is chosen: plot_style imports matplotlib (heavy, plots only)
    from ..plot_style import OTHER, plain_log_ticks, variant_style

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120, layout="constrained")
    series: dict[tuple, list[SpeedPoint]] = {}
    for p in points:
        series.setdefault((p.method, p.sampler), []).append(p)
    # sampler on before off, whatever order the points came in: the legend reads the same
    others = iter(EXTRA_STYLES)  # methods the shared style does not know (compare's rows)
    for (method, sampler), pts in sorted(series.items(), key=lambda kv: kv[0][1] is False):
        pts = sorted(pts, key=lambda p: p.sections or 0)
        name = method if sampler is None else f"{method}, sampler {'on' if sampler else 'off'}"
        style = variant_style(method, sampler)
        if style["color"] == OTHER["color"] and len(series) > 1:
            style = {**style, **next(others, {})}
        ax.plot([p.ms_per_frame for p in pts], [p.psnr for p in pts], label=name,
                **style)  # fmt: skip
        for p in pts:
            if p.sections is not None:
                ax.annotate(f"N={p.sections}", (p.ms_per_frame, p.psnr), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")  # fmt: skip
    front = [points[i] for i in pareto_front(points)]
    ax.step([p.ms_per_frame for p in front], [p.psnr for p in front], "k--", where="post", lw=1,
            label="Pareto front", zorder=0)  # fmt: skip
    ax.scatter([p.ms_per_frame for p in front], [p.psnr for p in front], s=90,
               facecolors="none", edgecolors="k", zorder=3)  # fmt: skip
    ax.set_xscale("log")
    plain_log_ticks(ax.xaxis)
    ax.set_xlabel("time per frame (ms, log scale)")
    ax.set_ylabel("PSNR (dB)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if protocol:
        fig.get_layout_engine().set(rect=(0, 0.08, 1, 0.92))  # room for the protocol line
        fig.text(0.01, 0.01, protocol, fontsize=6, ha="left", va="bottom", wrap=True)
    save_figure(fig, path, dpi="figure", bbox_inches=None)
    return Path(path)


@dataclass(frozen=True)
class MatmulThroughput:
    shape: tuple[int, int, int]  # (m, k, n): [m, k] @ [k, n]
    device: str
    dtype: str
    seconds: float  # median time of one matmul
    gflops: float  # 2·m·k·n / seconds / 1e9


def matmul_gflops(
    m: int, k: int, n: int, device="cpu", dtype=None, warmup: int = 2, repeats: int = 5
) -> MatmulThroughput:
    """GFLOP/s of ``[m, k] @ [k, n]`` on ``device`` (median of ``repeats``, after warm-up).

    The reference for the renderer's achieved GFLOP/s with the same layer shapes: e.g. rays ×
    hidden width × hidden width for one hidden layer.
    """
    import torch

    dev = torch.device(device)
    dtype = dtype or torch.float32
    a = torch.randn(m, k, device=dev, dtype=dtype)
    b = torch.randn(k, n, device=dev, dtype=dtype)
    times = []
    with torch.no_grad():
        for i in range(warmup + repeats):
            synchronize(dev)
            t0 = time.perf_counter()
            a @ b
            synchronize(dev)
            if i >= warmup:
                times.append(time.perf_counter() - t0)
    sec = sorted(times)[len(times) // 2]
    return MatmulThroughput((m, k, n), str(dev), str(dtype).removeprefix("torch."), sec,
                            2.0 * m * k * n / sec / 1e9)  # fmt: skip
