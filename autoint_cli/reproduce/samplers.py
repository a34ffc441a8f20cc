"""``autoint reproduce samplers``: the samplers side by side at equal CPU time.

Vocabulary: a *setting* is a scene variant (`SCENES`: ``lego``, ``lego_nobox`` — the paper's
[near, far] = [2, 6] without the carved box —, ``fern``, ``builtin``); a *run* one (setting,
N, sampler, seed), trained in ``OUT/<setting>/N<n>_<sampler>_s<seed>`` for ``minutes``
CPU-minutes on 1 thread (``train.clock=cpu``: the extra passes of a sampler cost it steps);
its *row* its evaluation (`evaluate`, in a worker process: test PSNR over every ``every``-th
view, fresh renders timed in ms/frame, nominal and actual evaluations per ray, the width of the
section holding the surface relative to a uniform one, and the posts and weights of a few test
rays for the plot).

Writes ``OUT/table.md`` (per setting and N: mean ± spread over the seeds of every sampler, and
each sampler's gain over uniform posts), ``OUT/results.json`` (run → row), ``OUT/psnr.png``
(PSNR against N per setting) and ``OUT/posts.png`` (posts against depth along test rays at one
N). Finished run folders are reused (``autoint train`` resumes them).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path

from ..errors import UserError
from ..fileio import read_json, save_figure, write_json, write_text
from ..jobs import Job, run_all


class _Samplers(Mapping):
    """sampler → ``--set`` items: every registered sampler kind (`render.samplers`: a plugin's
    too), and ``grid-colour``, the grid with the view input in the colour only
    (`field.view_input`), so one study trains it beside uniform posts of the paper's layout."""

    def _items(self) -> dict[str, list[str]]:
        from ..render.samplers import sampler_names  # torch: not at the CLI's start-up

        items = {kind: [f"field.sampler.kind={kind}"] for kind in sampler_names()}
        items["grid-colour"] = ["field.sampler.kind=grid", "field.view_input=colour"]
        return items

    def __getitem__(self, kind: str) -> list[str]:
        return self._items()[kind]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())


SAMPLERS = _Samplers()
#: sampler → what its posts are called in tables where it is not plain "<sampler> posts"
POSTS_LABELS = {"grid-colour": "grid posts, view input to the colour only"}
#: setting → (preset, scene folder under the data root, ``--set`` items)
SCENES = {
    "lego": ("blender/cpu", "nerf_synthetic/lego", []),
    "lego_nobox": ("blender/cpu", "nerf_synthetic/lego", ["data.aabb=null"]),
    "fern": ("llff/cpu", "nerf_llff_data/fern", []),
    # the GPU study's scale (scripts/gpu_study.sh): lego at 400×400, fern at 504×378
    "lego400": ("blender/cpu", "nerf_synthetic/lego", ["data.factor=2"]),
    "fern400": ("llff/cpu", "nerf_llff_data/fern", ["data.factor=8"]),
    "builtin": ("builtin", "builtin", []),
}
ROW_FILE = "samplers_row.json"  # a worker's row, in the run folder
TRACE_RAYS = 4  # test rays whose posts the plot shows


def run_name(n: int, sampler: str, seed: int) -> str:
    return f"N{n}_{sampler}_s{seed}"


def plan(args) -> list[tuple[str, int, str, int]]:
    """(setting, N, sampler, seed) of every run, the most expensive N first."""
    return [
        (setting, n, sampler, seed)
        for setting in args.settings
        for n in sorted(args.sections, reverse=True)
        for seed in args.seeds
        for sampler in args.samplers
        if not (sampler == "paper" and n < 2)
    ]


def folder(args, setting: str, n: int, sampler: str, seed: int) -> Path:
    return args.out / setting / run_name(n, sampler, seed)


def clock(args) -> str:
    """The budget's clock: the process's CPU time on the CPU (other users of a shared machine
    do not shrink a run's budget), the wall clock on a GPU (its time is the wall time)."""
    return "cpu" if getattr(args, "device", "cpu") == "cpu" else "wall"


def train_command(args, setting: str, n: int, sampler: str, seed: int) -> list[str]:
    preset, scene, extra = SCENES[setting]
    data = "builtin" if scene == "builtin" else str(args.data_root / scene)
    items = [
        f"field.n_sections={n}",
        *SAMPLERS[sampler],
        *extra,
        *args.overrides,
        f"train.seed={seed}",
        f"train.max_minutes={args.minutes:g}",
        f"train.clock={clock(args)}",
        "train.steps=1000000",
        "train.threads=1",
        f"device={getattr(args, 'device', 'cpu')}",
    ]
    cmd = [sys.executable, "-m", "autoint_cli", "train", preset, "--data", data]
    cmd += ["--run-dir", str(folder(args, setting, n, sampler, seed))]
    return cmd + [a for item in items for a in ("--set", item)]


def trace_pixels(image, background, k: int = TRACE_RAYS) -> list[int]:
    """``k`` pixel indices of a view, evenly spaced among those that differ from the background
    (all pixels when there is none): the rays the posts plot follows."""
    import numpy as np

    flat = image.reshape(-1, 3).numpy()
    keep = np.arange(len(flat))
    if background is not None:
        fg = np.abs(flat - background.numpy()).max(-1) > 0.05
        keep = keep[fg] if fg.any() else keep
    return [int(keep[i]) for i in np.linspace(0, len(keep) - 1, k + 2)[1:-1].round().astype(int)]


def evaluate(run_dir: Path, every: int, device: str = "cpu") -> dict:
    """The row of one trained run (see the module)."""
    import numpy as np
    import torch

    from ..runs import open_run

    torch.set_num_threads(1)
    run = open_run(run_dir, torch.device(device))
    model, source = run.model, run.source
    # the model contract: the render keeps each ray's posts and section weights
    options = dataclasses.replace(run.options(), keep_samples=True)
    views, bg = range(0, source.num_views("test"), every), source.background
    with torch.no_grad():  # the scores, evaluations per ray and ms/frame: the one eval path
        (scored,) = run.evaluate("test", every=every, reuse=False)
    widths = []
    with torch.no_grad():
        for i in views:  # the posts of each view, for the width of the surface's section
            rays, image = source.view("test", i)
            out = model.render(rays, bg, options)
            posts = out.samples
            hit = (out.acc > 0.5) & (posts[:, -1] > posts[:, 0])
            if bool(hit.any()):
                posts, w = posts[hit], out.weights[hit, : posts.shape[-1] - 1]
                width = posts.diff(dim=-1).gather(-1, w.argmax(-1, keepdim=True)).squeeze(-1)
                uniform = (rays.far[hit] - rays.near[hit]) / (posts.shape[-1] - 1)
                widths.append(width / uniform)
        rays, image = source.view("test", 0)
        pick = torch.tensor(trace_pixels(image, bg))
        traced = model.render(rays[pick], bg, options)
        t_posts, t_w = traced.samples, traced.weights
    return {
        "N": run.cfg.field.n_sections,
        **scored.scene.values,
        "steps": run.step,
        "train_cpu_minutes": float(run.state.get("train_cpu_seconds", 0.0)) / 60.0,
        "ms_per_frame": float(np.median(scored.stats["ms_per_frame"])),
        "evals_per_ray": int(scored.stats["evals_per_ray"]),
        "evals_per_ray_actual": scored.stats["evals_per_ray_actual"],
        "surface_width": float(torch.cat(widths).mean()) if widths else None,
        "trace": {"pixels": pick.tolist(), "posts": t_posts.tolist(), "weights": t_w.tolist()},
        "views": len(views),
    }


def spread(values: list[float]) -> str:
    """``mean ± half-range`` of a few seeds (``mean`` alone for one)."""
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.fmean(values):.2f} ± {(max(values) - min(values)) / 2:.2f}"


def table(args, rows: dict[str, dict]) -> list[str]:
    """Per setting: a row per sampler, a column per N (mean ± half-range over the seeds), then
    each sampler's gain over uniform posts (difference of the means) and the cost columns."""
    lines = []
    for setting in args.settings:
        ns = sorted(args.sections)
        got = {
            (s, n): [rows[k]["psnr"] for k in _keys(args, setting, n, s) if k in rows]
            for s in args.samplers
            for n in ns
        }
        # only the N and samplers this setting has runs of
        ns = [n for n in ns if any(got[s, n] for s in args.samplers)]
        samplers = [s for s in args.samplers if any(got[s, n] for n in ns)]
        if not ns:
            continue
        lines += [f"### {setting}", "", "| sampler | " + " | ".join(f"N={n}" for n in ns) + " |"]
        lines.append("|---|" + "---|" * len(ns))
        for s in samplers:
            cells = [spread(got[s, n]) if got[s, n] else "–" for n in ns]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        for s in samplers:
            if s == "uniform" or "uniform" not in samplers:
                continue
            cells = []
            for n in ns:
                a, b = got[s, n], got["uniform", n]
                gain = statistics.fmean(a) - statistics.fmean(b) if a and b else None
                cells.append("–" if gain is None else f"{gain:+.2f}")
            lines.append(f"| gain of {s} | " + " | ".join(cells) + " |")
        lines += ["", _cost_table(args, setting, rows), ""]
    return lines


def _keys(args, setting, n, sampler) -> list[str]:
    return [f"{setting}/{run_name(n, sampler, seed)}" for seed in args.seeds]


def _cost_table(args, setting: str, rows: dict[str, dict]) -> str:
    """Steps, ms/frame, evaluations per ray (nominal, actual) and surface-section width per
    sampler and N (means over the seeds)."""
    head = "| sampler | N | steps | ms/frame | evals/ray | actual | surface section / uniform |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for n in sorted(args.sections):
        for s in args.samplers:
            got = [rows[k] for k in _keys(args, setting, n, s) if k in rows]
            if not got:
                continue

            def mean(key: str, got=got) -> float:
                return statistics.fmean(r[key] for r in got)

            widths = [r["surface_width"] for r in got if r["surface_width"] is not None]
            width = f"{statistics.fmean(widths):.2f}" if widths else "–"
            lines.append(
                f"| {s} | {n} | {mean('steps'):.0f} | {mean('ms_per_frame'):.0f} | "
                f"{got[0]['evals_per_ray']} | {mean('evals_per_ray_actual'):.1f} | {width} |"
            )
    return "\n".join(lines)


def plot_psnr(args, rows: dict[str, dict], path: Path) -> Path:
    """Test PSNR against N (log₂ axis), one panel per setting, a line per sampler (the mean
    over seeds), the seeds as dots."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(args.settings), figsize=(4.5 * len(args.settings), 3.6),
                             dpi=100, layout="constrained", squeeze=False)  # fmt: skip
    for ax, setting in zip(axes[0], args.settings, strict=True):
        for s in args.samplers:
            pts = [
                (n, [rows[k]["psnr"] for k in _keys(args, setting, n, s) if k in rows])
                for n in sorted(args.sections)
            ]
            pts = [(n, v) for n, v in pts if v]
            if not pts:
                continue
            (line,) = ax.plot([n for n, _ in pts], [statistics.fmean(v) for _, v in pts],
                              marker="o", label=s)  # fmt: skip
            for n, v in pts:
                ax.scatter([n] * len(v), v, s=8, color=line.get_color(), alpha=0.5)
        ax.set_xscale("log", base=2)
        ax.set_xticks(sorted(args.sections), [str(n) for n in sorted(args.sections)])
        ax.set_title(f"{setting}: {args.minutes:g} CPU-min per run", fontsize=9)
        ax.set_xlabel("sections N")
        ax.set_ylabel("test PSNR (dB)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path, dpi="figure", bbox_inches=None)
    return path


def plot_posts(args, rows: dict[str, dict], n: int, path: Path) -> Path:
    """Posts against depth along `TRACE_RAYS` test rays of view 0, per setting (rows) and ray
    (columns): a line of posts per sampler (seed 0 when present), each section's compositing
    weight as a bar."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    settings = [s for s in args.settings if any(k.startswith(f"{s}/N{n}_") for k in rows)]
    if not settings:
        raise UserError(f"{args.out}: no runs at N={n} to plot the posts of")
    size = (3.2 * TRACE_RAYS, 2.4 * len(settings))
    fig, axes = plt.subplots(len(settings), TRACE_RAYS, figsize=size, dpi=100,
                             layout="constrained", squeeze=False)  # fmt: skip
    for row, setting in zip(axes, settings, strict=True):
        for j, ax in enumerate(row):
            for level, s in enumerate(args.samplers):
                key = next((k for k in _keys(args, setting, n, s) if k in rows), None)
                if key is None:
                    continue
                posts = rows[key]["trace"]["posts"][j]
                w = rows[key]["trace"]["weights"][j]
                (line,) = ax.plot(posts, [level] * len(posts), "|-", ms=10, label=s)
                lefts, widths = posts[:-1], [b - a for a, b in zip(posts, posts[1:])]
                ax.bar(lefts, [0.8 * x for x in w], widths, bottom=level, align="edge",
                       color=line.get_color(), alpha=0.35)  # fmt: skip
            ax.set_yticks(range(len(args.samplers)), args.samplers, fontsize=7)
            ax.set_xlabel("depth t", fontsize=8)
            ax.set_title(f"{setting}, ray {j + 1}", fontsize=8)
    fig.suptitle(f"posts at N={n} (bars: each section's weight)", fontsize=9)
    save_figure(fig, path, dpi="figure", bbox_inches=None)
    return path


def study(args) -> str:
    """Train (unless ``args.eval_only``), evaluate, write the outputs; returns the table."""
    runs = plan(args)
    for setting in args.settings:
        scene = SCENES[setting][1]
        if scene != "builtin" and not (args.data_root / scene).is_dir():
            raise UserError(f"{args.data_root / scene}: not found (see `autoint download`)")
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for r in runs:
        (args.out / r[0]).mkdir(exist_ok=True)
        log = folder(args, *r).with_suffix(".log")
        jobs.append(Job(f"{r[0]}/{run_name(*r[1:])}", train_command(args, *r), log, 1))
    if not args.eval_only:
        print(f"training {len(jobs)} runs, {args.minutes:g} CPU-min each", flush=True)
        run_all(jobs, args.parallel)
    evals = [
        Job(
            j.name,
            [
                sys.executable,
                "-m",
                "autoint_cli",
                "reproduce",
                "samplers",
                "--worker",
                str(args.out / j.name),
                "--every",
                str(args.every),
                "--device",
                getattr(args, "device", "cpu"),
            ],  # fmt: skip
            (args.out / j.name).with_suffix(".eval.log"),
            1,
        )
        for j in jobs
        if (args.reevaluate or not (args.out / j.name / ROW_FILE).is_file())
        and (args.out / j.name / "config.yaml").is_file()  # --eval-only: the runs there are
    ]
    if evals:
        print(f"evaluating {len(evals)} runs (every {args.every}th test view)", flush=True)
        run_all(evals, args.parallel)
    rows = {
        j.name: read_json(args.out / j.name / ROW_FILE)
        for j in jobs
        if (args.out / j.name / ROW_FILE).is_file()
    }
    if not rows:
        raise UserError(f"{args.out}: no evaluated runs")
    head = (
        f"Samplers at equal CPU time: {args.minutes:g} CPU-minutes per run (1 thread), seeds "
        f"{', '.join(map(str, args.seeds))}; test PSNR (dB) over every {args.every}th test view, "
        "integral renderer; mean ± half-range over the seeds"
    )
    text = "\n".join([head, "", *table(args, rows)])
    write_text(args.out / "table.md", text + "\n")
    write_json(args.out / "results.json", rows)
    plot_psnr(args, rows, args.out / "psnr.png")
    plot_posts(args, rows, args.posts_n or sorted(args.sections)[len(args.sections) // 2],
               args.out / "posts.png")  # fmt: skip
    return text
