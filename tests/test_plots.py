"""The figures: one colour/marker per variant everywhere, plain-number log ticks, PNGs written
from tiny fake data (speed plot, autoint reproduce fig6's plot, the experiments' plots)."""

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg", force=True)
import matplotlib.pyplot as plt  # noqa: E402

from autoint_cli.evaluation.speed import SpeedPoint, plot_speed  # noqa: E402
from autoint_cli.experiments import integral_1d, multivar  # noqa: E402
from autoint_cli.plot_style import (  # noqa: E402
    SAMPLER,
    UNIFORM,
    PlainLogFormatter,
    plain_log_ticks,
    plain_number,
    variant_style,
)
from autoint_cli.reproduce import fig6  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_plain_number_never_writes_an_exponent():
    assert plain_number(20.000000000000004) == "20"
    assert [plain_number(x) for x in (2000, 0.05, 1e6, 3.0, 1e-4)] == [
        "2000",
        "0.05",
        "1000000",
        "3",
        "0.0001",
    ]


def drawn_labels(axis) -> list[str]:
    axis.figure.canvas.draw()
    ticks = axis.get_ticklabels() + axis.get_ticklabels(minor=True)
    return [t.get_text() for t in ticks if t.get_text()]


def test_log_axis_labels_are_plain_numbers():
    fig, ax = plt.subplots()
    ax.plot([12, 70], [1, 2])
    ax.set_xscale("log")
    default = drawn_labels(ax.xaxis)  # matplotlib's own: mathtext, 2\times10^{1}
    assert any("times" in s for s in default)
    plain_log_ticks(ax.xaxis)
    labels = drawn_labels(ax.xaxis)
    assert "20" in labels and not any("times" in s or "^" in s for s in labels)
    assert isinstance(ax.xaxis.get_minor_formatter(), PlainLogFormatter)
    plt.close(fig)


def test_one_convention_sampler_orange_uniform_blue_paper_hollow():
    on, off = variant_style("AutoInt", True), variant_style("AutoInt", False)
    assert (on["color"], on["marker"]) == (SAMPLER["color"], SAMPLER["marker"])
    assert (off["color"], off["marker"]) == (UNIFORM["color"], UNIFORM["marker"])
    assert on["color"] != off["color"] and on["marker"] != off["marker"]
    paper = variant_style("AutoInt", True, paper=True)
    assert paper["color"] == on["color"] and paper["markerfacecolor"] == "none"
    assert variant_style("NeRF", None)["color"] not in (on["color"], off["color"])


def points():
    pts = []
    for n, ms in ((2, 15.0), (8, 30.0), (32, 90.0)):
        pts.append(SpeedPoint("AutoInt", n, False, 18 + n / 8, ms, n, 1e5 * n))
        pts.append(SpeedPoint("AutoInt", n, True, 18.5 + n / 8, 1.2 * ms, n, 1.1e5 * n))
    return pts + [SpeedPoint("NeRF", None, None, 24.0, 400.0, 192, 2e7)]


def lines_by_label(ax) -> dict:
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_speed_plot_png_in_the_shared_style(tmp_path, monkeypatch):
    captured = {}
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: captured.setdefault("fig", fig))
    path = plot_speed(points(), tmp_path / "speed.png", "tiny", protocol="a protocol line")
    monkeypatch.setattr(plt, "close", real_close)
    assert is_png(path)
    ax = captured["fig"].axes[0]
    lines = lines_by_label(ax)
    on, off = lines["AutoInt, sampler on"], lines["AutoInt, sampler off"]
    assert (on.get_color(), on.get_marker()) == (SAMPLER["color"], SAMPLER["marker"])
    assert (off.get_color(), off.get_marker()) == (UNIFORM["color"], UNIFORM["marker"])
    labels = drawn_labels(ax.xaxis)
    assert "20" in labels and not any("times" in s for s in labels)
    real_close(captured["fig"])


def fig6_rows():
    rows = {}
    for n, psnr in ((2, 17.1), (8, 18.9), (64, 19.5)):
        rows[fig6.run_name(n, False)] = {"N": n, "sampler": False, "psnr": psnr}
        rows[fig6.run_name(n, True)] = {
            "N": n,
            "sampler": True,
            "psnr": psnr + 0.1,
            "psnr_uniform_posts": psnr,
        }
    return rows


def test_fig6_plot_uses_the_same_colours_and_distinct_markers(tmp_path, monkeypatch):
    captured = {}
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: captured.setdefault("fig", fig))
    path = fig6.plot(fig6_rows(), [2, 8, 64], tmp_path / "fig6.png", "tiny")
    monkeypatch.setattr(plt, "close", real_close)
    assert is_png(path)
    lines = lines_by_label(captured["fig"].axes[0])
    ours_on = lines["with sampling network (ours)"]
    ours_off = lines["without sampling network (ours)"]
    paper_on = lines["with sampling network (paper, 800², days of GPU)"]
    assert (ours_on.get_color(), ours_on.get_marker()) == (SAMPLER["color"], SAMPLER["marker"])
    assert (ours_off.get_color(), ours_off.get_marker()) == (UNIFORM["color"], UNIFORM["marker"])
    assert paper_on.get_color() == SAMPLER["color"] and paper_on.get_linestyle() == "--"
    real_close(captured["fig"])


def test_experiment_plots_keep_the_suptitle_clear_of_the_panel_titles(tmp_path, monkeypatch):
    x = np.linspace(-1, 1, 50)
    result = {
        "arrays": {"x": x, "f": x, "f_hat": x, "F": x**2 / 2, "phi": x**2 / 2},
        "trained": {"integral_relative_rmse": 1e-3},
    }
    captured = {}
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: captured.setdefault("fig", fig))
    integral_1d.plot(result, tmp_path / "1d.png")
    monkeypatch.setattr(plt, "close", real_close)
    fig = captured["fig"]
    assert is_png(tmp_path / "1d.png")
    renderer = fig.canvas.get_renderer()
    sup = fig._suptitle.get_window_extent(renderer)
    for ax in fig.axes:
        assert ax.title.get_window_extent(renderer).y1 <= sup.y0  # below, not overlapping
    real_close(fig)

    img = np.outer(x, x)
    targets = {
        "poly": {
            "mc_samples": [10, 100, 1000],
            "mc_mae": [0.1, 0.03, 0.01],
            "mean_abs_integral": 1.0,
            "trained": {"relative": 0.02},
            "autoint_evaluations_per_box": 4,
        }
    }
    multivar.plot(
        {"arrays": {"poly": {"f": img, "fit": img}}, "targets": targets}, tmp_path / "mv.png"
    )
    assert is_png(tmp_path / "mv.png")
