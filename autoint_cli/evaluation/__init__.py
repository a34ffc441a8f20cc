"""Evaluation records, paper-layout tables (with the published numbers) and speed reports.

Pure functions over metric values: rendering and metric computation happen elsewhere.
"""

from .records import (
    SceneMetrics,
    ViewMetrics,
    aggregate,
    read_csv,
    read_metrics_json,
    row_label,
    write_csv,
    write_metrics_json,
)
from .speed import (
    MatmulThroughput,
    SpeedPoint,
    matmul_gflops,
    pareto_front,
    plot_speed,
    read_speed_csv,
    speed_markdown,
    write_speed_csv,
)
from .tables import (
    EvalProtocol,
    MetricTable,
    paper_tables,
    print_rich,
    render_rich_text,
    scene_tables,
    to_latex,
    to_markdown,
    to_rich,
)

__all__ = [
    "EvalProtocol",
    "MatmulThroughput",
    "MetricTable",
    "SceneMetrics",
    "SpeedPoint",
    "ViewMetrics",
    "aggregate",
    "matmul_gflops",
    "paper_tables",
    "pareto_front",
    "plot_speed",
    "print_rich",
    "read_csv",
    "read_metrics_json",
    "read_speed_csv",
    "render_rich_text",
    "row_label",
    "scene_tables",
    "speed_markdown",
    "to_latex",
    "to_markdown",
    "to_rich",
    "write_csv",
    "write_metrics_json",
    "write_speed_csv",
]
