"""Time to quality: test PSNR against training time, and when each method reaches the others'.

Vocabulary: a *curve* is one method's test PSNR at points of its training budget,
``[(seconds, psnr), …]`` in increasing time (`autoint compare` scores the snapshots a run keeps
at every tenth of its budget). The speed side (ms/frame, the Pareto front) is `speed`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ..fileio import save_figure


def time_to_reach(curve: Sequence[tuple[float, float]], target: float) -> float | None:
    """The first training time at which ``curve`` reaches PSNR ``target`` (linear between its
    points), or None when it never does.

    Example::

        >>> time_to_reach([(0, 10.0), (60, 20.0), (120, 24.0)], 22.0)
        90.0
    """
    prev = None
    for t, psnr in curve:
        if psnr >= target:
            if prev is None or prev[1] >= target:
                return float(t)
            (t0, p0) = prev
            return float(t0 + (target - p0) / (psnr - p0) * (t - t0))
        prev = (t, psnr)
    return None


def time_to_quality_lines(curves: Mapping[str, Sequence[tuple[float, float]]]) -> list[str]:
    """For each pair of methods, the training time one needs to reach the other's final PSNR
    (Markdown table: rows reach the columns' final PSNR)."""
    names = [n for n in curves if curves[n]]
    finals = {n: curves[n][-1][1] for n in names}
    head = "| reaches → | " + " | ".join(f"{n} ({finals[n]:.2f} dB)" for n in names) + " |"
    lines = [head, "|" + "---|" * (len(names) + 1)]
    for a in names:
        cells = []
        for b in names:
            t = time_to_reach(curves[a], finals[b])
            cells.append("–" if t is None else f"{t / 60:.1f} min")
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    return lines


def plot_curves(curves: Mapping[str, Sequence[tuple[float, float]]], path: Path, title="") -> None:
    """Test PSNR against training CPU-minutes, one line per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, curve in curves.items():
        if curve:
            ax.plot([t / 60 for t, _ in curve], [p for _, p in curve], marker="o", ms=3, label=name)
    ax.set_xlabel("training CPU-minutes")
    ax.set_ylabel("test PSNR (dB)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, bbox_inches=None)


def _pyplot():
    """pyplot on the Agg backend (no display needed); matplotlib loads only when a plot is
    made (its import costs ~0.3 s of every command's start-up otherwise)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
