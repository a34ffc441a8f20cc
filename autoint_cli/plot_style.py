"""One look for every figure: the colour and marker of each variant, plain-number log ticks.

Variants (the same in ``speed.png`` of ``autoint eval --speed``, ``autoint reproduce fig6``'s plot
and the experiments' figures):

- **sampler**: AutoInt's posts placed by the sampling network — orange circles;
- **uniform**: evenly spaced posts (no sampling network, or one switched off) — blue squares;
- **NeRF**: green triangles; any other method without that choice: grey diamonds.

Our measurements are solid lines with filled markers; published (paper) values are dashed with
hollow markers of the same colour.

Example::

    ax.plot(x, y, **variant_style("AutoInt", sampler=True), label="with sampler")
    plain_log_ticks(ax.xaxis)          # 20, 50, 100 rather than 2×10¹, 5×10¹, 10²
"""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import LogFormatter

SAMPLER = {"color": "tab:orange", "marker": "o"}
UNIFORM = {"color": "tab:blue", "marker": "s"}
METHODS = {"NeRF": {"color": "tab:green", "marker": "^"}}
OTHER = {"color": "tab:gray", "marker": "D"}


def variant_style(method: str, sampler: bool | None, paper: bool = False) -> dict:
    """``Axes.plot`` keywords for ``method`` with the sampler on/off (None: no such choice).

    ``paper``: the dashed, hollow-marker look of published values.
    """
    base = {True: SAMPLER, False: UNIFORM}.get(sampler) or METHODS.get(method, OTHER)
    if paper:
        return {**base, "linestyle": "--", "markerfacecolor": "none", "alpha": 0.6, "ms": 4}
    return {**base, "linestyle": "-", "ms": 5}


def plain_number(x: float, pos=None) -> str:
    """A tick value as a plain number: 20 → "20", 0.05 → "0.05", 2000 → "2000".

    Rounded to 6 significant digits first, so a tick at 20.000000000000004 still reads "20".
    """
    return np.format_float_positional(float(f"{x:.6g}"), trim="-")  # never an exponent


class PlainLogFormatter(LogFormatter):
    """matplotlib's choice of which log-axis ticks to label (decades, and some of the ticks
    between them on a short axis), written as plain numbers instead of 2×10¹."""

    def _num_to_string(self, x, vmin, vmax):
        return plain_number(x)


def plain_log_ticks(axis) -> None:
    """Label a log-scaled ``axis`` (``ax.xaxis`` / ``ax.yaxis``) with plain numbers, major and
    minor ticks alike (call after ``set_xscale("log")``: setting the scale resets formatters)."""
    base = axis.get_transform().base
    axis.set_major_formatter(PlainLogFormatter(base))
    axis.set_minor_formatter(PlainLogFormatter(base, labelOnlyBase=False))
