"""Records, tables (exact Markdown / LaTeX), paper comparison, speed report and Pareto front."""

import math
from pathlib import Path

import pytest

from autoint_cli.evaluation import (
    EvalProtocol,
    SceneMetrics,
    SpeedPoint,
    ViewMetrics,
    aggregate,
    matmul_gflops,
    paper_tables,
    pareto_front,
    plot_speed,
    read_csv,
    read_metrics_json,
    read_speed_csv,
    render_rich_text,
    scene_tables,
    speed_markdown,
    to_latex,
    to_markdown,
    write_csv,
    write_metrics_json,
    write_speed_csv,
)

PROTOCOL = EvalProtocol("Blender", "test", 2, "100×100", "white", "LPIPS v0.1, AlexNet")


def views():
    return [
        ViewMetrics("lego", "AutoInt", 8, "r_0", 24.0, 0.90, 0.20),
        ViewMetrics("lego", "AutoInt", 8, "r_1", 26.0, 0.92, 0.10),
        ViewMetrics("chair", "AutoInt", 8, "r_0", 30.0, 0.95, None),
        ViewMetrics("lego", "NeRF", None, "r_0", math.inf, 1.0, 0.0),
    ]


def test_aggregate_means_per_scene_and_keeps_inf_and_missing_lpips():
    scenes = aggregate(views(), {"lpips": "LPIPS unavailable: no weights"})
    by = {(s.label, s.scene): s for s in scenes}
    lego = by["AutoInt N=8", "lego"]
    assert (lego.views, lego.psnr, lego.ssim, lego.lpips) == (
        2,
        25.0,
        pytest.approx(0.91),
        pytest.approx(0.15),
    )
    chair = by["AutoInt N=8", "chair"]
    assert chair.lpips is None and chair.lpips_note == "LPIPS unavailable: no weights"
    assert by["NeRF", "lego"].psnr == math.inf


def test_json_and_csv_round_trip(tmp_path):
    v = views()
    s = aggregate(v)
    write_metrics_json(tmp_path / "m.json", views=v, scenes=s, protocol=PROTOCOL.as_dict())
    assert '"inf"' in (tmp_path / "m.json").read_text()  # valid JSON, no bare Infinity
    v2, s2, proto = read_metrics_json(tmp_path / "m.json")
    assert (v2, s2, proto["resolution"]) == (v, s, "100×100")
    write_csv(tmp_path / "views.csv", v)
    write_csv(tmp_path / "scenes.csv", s)
    assert read_csv(tmp_path / "views.csv") == v
    assert read_csv(tmp_path / "scenes.csv") == s
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_markdown_exact_with_mean_column_and_inf():
    scenes = [
        SceneMetrics("lego", "AutoInt", 8, 2, 25.0, 0.9, 0.15),
        SceneMetrics("chair", "AutoInt", 8, 2, 30.0, 0.95, 0.05),
        SceneMetrics("lego", "NeRF", None, 2, math.inf, 1.0, 0.0),
    ]
    md = to_markdown(scene_tables(scenes), PROTOCOL)
    blocks = md.split("\n\n")
    assert blocks[0] == (
        "| PSNR ↑ | Chair | Lego | mean |\n"
        "|---|---|---|---|\n"
        "| AutoInt N=8 | 30.00 | 25.00 | 27.50 |\n"
        "| NeRF | — | ∞ | — |"
    )
    assert blocks[2].splitlines()[2] == "| AutoInt N=8 | 0.050 | 0.150 | 0.100 |"
    assert "Protocol: Blender, test split, 2 views, 100×100, white background." in md
    assert "as tf.image.ssim" in md and "LPIPS v0.1, AlexNet" in md


def test_latex_exact():
    scenes = [
        SceneMetrics("lego", "AutoInt", 8, 2, 25.0, 0.9, None, lpips_note="LPIPS unavailable: x")
    ]
    tex = to_latex(scene_tables(scenes), PROTOCOL).splitlines()
    assert tex[:8] == [
        r"\begin{table}[t]",
        r"\centering",
        r"\begin{tabular}{lcc}",
        r"\toprule",
        r"PSNR $\uparrow$ & Lego & mean \\",
        r"\midrule",
        r"AutoInt N=8 & 25.00 & 25.00 \\",
        r"\midrule",
    ]
    assert r"AutoInt N=8 & -- & -- \\" in tex
    assert tex[-2].startswith(r"\caption{LPIPS unavailable: x Protocol: Blender")
    assert r"100$\times$100" in tex[-2] and r"$\sigma$=1.5" in tex[-2]


def test_paper_comparison_rows_and_differences():
    scenes = [SceneMetrics("Lego", "AutoInt", 8, 200, 24.09, 0.910, 0.200)]
    psnr, ssim, lpips = scene_tables(scenes, compare_paper=True)
    labels = [r.label for r in psnr.rows]
    assert labels[:3] == ["AutoInt N=8", "AutoInt N=8 (paper)", "Δ vs paper"]
    assert "NeRF (paper)" in labels and "Neural Volumes (paper)" in labels
    assert psnr.cells(psnr.rows[2]) == [pytest.approx(-1.00), pytest.approx(-1.00)]
    assert ssim.cells(ssim.rows[2])[0] == pytest.approx(0.010)
    assert lpips.cells(lpips.rows[2])[0] == pytest.approx(0.025)
    md = to_markdown([psnr, ssim, lpips], PROTOCOL)
    assert "| Δ vs paper | -1.00 | -1.00 |" in md and "Source: Lindell, Martel, Wetzstein" in md
    text = render_rich_text([psnr, ssim, lpips], PROTOCOL)
    assert "Δ vs paper" in text and "LPIPS v0.1" in text


def test_llff_scene_names_match_the_paper_loosely():
    scenes = [SceneMetrics("trex", "AutoInt", 32, 7, 27.0, 0.9, 0.1)]
    (psnr, *_) = scene_tables(scenes, compare_paper=True)
    assert psnr.scenes == ["T-Rex"] and psnr.dataset == "llff"
    assert psnr.cells(psnr.rows[2])[0] == pytest.approx(27.0 - 27.18)


def test_shipped_paper_numbers_match_the_shared_tables():
    data = paper_tables()
    assert "supplementary" in data["source"]
    blender = data["datasets"]["blender"]["metrics"]
    assert blender["psnr"]["AutoInt N=32"]["Lego"] == 27.26
    assert data["datasets"]["llff"]["metrics"]["lpips"]["NeRF"]["Fortress"] == 0.024
    assert data["figure6"]["with_sampler"][-1] == 26.94
    # Our mean column over all eight scenes reproduces the mean in tables.md.
    rows = [
        SceneMetrics(s, "X", None, 1, 0.0, 0.0, 0.0) for s in data["datasets"]["blender"]["scenes"]
    ]
    (psnr, *_) = scene_tables(rows, compare_paper=True)
    means = {r.label: psnr.cells(r)[-1] for r in psnr.rows if r.kind == "paper"}
    assert means["NeRF (paper)"] == pytest.approx(31.01, abs=0.0051)
    assert means["AutoInt N=32 (paper)"] == pytest.approx(26.83, abs=0.0051)
    shared = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "tables.md"
    if shared.is_file():
        assert "| AutoInt N=16 | 25.65 | 21.30 | 23.95 | 31.28 |" in shared.read_text()


def speed_points():
    return [
        SpeedPoint("AutoInt", 2, False, 21.0, 10.0, 2, 1e5),
        SpeedPoint("AutoInt", 2, True, 22.0, 12.0, 4, 2e5),
        SpeedPoint("AutoInt", 4, False, 21.5, 15.0, 4, 2e5),  # dominated by N=2 sampler on
        SpeedPoint("AutoInt", 8, True, 24.0, 40.0, 16, 8e5),
        SpeedPoint("NeRF", None, None, 24.0, 400.0, 192, 1e8),  # same PSNR, slower: dominated
        SpeedPoint("NeRF", None, None, 31.0, 4000.0, 192, 1e8),
    ]


def test_pareto_front_on_a_hand_made_set():
    assert pareto_front(speed_points()) == [0, 1, 3, 5]
    assert pareto_front([]) == []


def test_speed_csv_markdown_and_plot(tmp_path):
    pts = speed_points()
    write_speed_csv(tmp_path / "speed.csv", pts)
    assert read_speed_csv(tmp_path / "speed.csv") == pts
    assert (tmp_path / "speed.csv").read_text().splitlines()[1].endswith(",1")
    md = speed_markdown(pts, "Lego, 100×100, CPU")
    assert "| AutoInt | 4 | off | 21.50 | 15.0 | 4 | 0.200 |  |" in md
    assert "| NeRF | — | — | 31.00 | 4000.0 | 192 | 100.000 | ★ |" in md
    assert md.rstrip().endswith("Protocol: Lego, 100×100, CPU")
    png = plot_speed(pts, tmp_path / "speed.png", title="t", protocol="p")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_matmul_gflops_is_positive():
    r = matmul_gflops(64, 32, 16, device="cpu", warmup=1, repeats=3)
    assert r.shape == (64, 32, 16) and r.gflops > 0 and r.seconds > 0
