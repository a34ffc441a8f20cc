"""Time to quality: when a PSNR curve reaches a target, the pairwise table, the plot."""

from __future__ import annotations

import pytest

from autoint_cli.evaluation.quality_curves import plot_curves, time_to_quality_lines, time_to_reach


@pytest.mark.parametrize(
    "curve, target, expected",
    [
        ([(0, 10.0), (60, 20.0), (120, 24.0)], 22.0, 90.0),  # between two points
        ([(30, 25.0), (60, 26.0)], 20.0, 30.0),  # above it at the first point
        ([(0, 10.0), (60, 20.0)], 20.0, 60.0),  # exactly at a point
        ([(0, 10.0), (60, 20.0)], 21.0, None),  # never
        ([], 1.0, None),
    ],
)
def test_time_to_reach(curve, target, expected):
    assert time_to_reach(curve, target) == expected


def test_the_table_says_when_each_method_reaches_the_others_final_psnr():
    curves = {"fast": [(60, 20.0), (600, 22.0)], "slow": [(60, 15.0), (600, 21.0)]}
    lines = time_to_quality_lines(curves)
    assert lines[0] == "| reaches → | fast (22.00 dB) | slow (21.00 dB) |"
    # fast reaches slow's 21 dB halfway between 60 s and 600 s: 330 s = 5.5 min
    assert lines[2] == "| fast | 10.0 min | 5.5 min |"
    assert lines[3] == "| slow | – | 10.0 min |"


def test_the_curves_plot_is_a_png(tmp_path):
    plot_curves({"a": [(60, 20.0), (120, 21.0)], "b": []}, tmp_path / "c.png", "t")
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
