"""``autoint view RUN``: a web viewer of a trained run (viser; the ``[viewer]`` extra)."""

from __future__ import annotations

from rich.console import Console

from ..errors import UserError
from ..runs import open_run
from ..viewer import require_viser
from ..viewer.serving import DEFAULT_PORT


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="view a run in the browser: move the camera, change N, inspect rays",
        description="Serve a web viewer of a trained run (viser): fly the camera, drag N and "
        "the sampler and watch the image, frame time and evaluations per ray change; depth, "
        "evaluation heat maps and the error at a test view; a ray inspector; camera paths "
        "saved for `autoint render --camera-path`. Needs the viewer extra: pip install "
        "'autoint[viewer]'.",
    )
    p.add_argument("run", help="run folder (made by autoint train)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="port to serve on (0: any)")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (0.0.0.0: every interface, reachable from other machines)",
    )
    p.add_argument(
        "--size",
        type=int,
        metavar="PIXELS",
        help="short side of the full-size frame (default: the run's views')",
    )
    p.add_argument("--device", help="auto, cpu, cuda, mps (default: the run's)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..viewer.server import Target, Viewer
    from ..viewer.serving import free_port

    require_viser()
    if args.size is not None and args.size < 1:
        raise UserError(f"--size {args.size}: must be ≥ 1")
    port = free_port(args.host, args.port)  # before the run loads: bad flags fail fast
    run_ = open_run(args.run, args.device)
    run_.state  # noqa: B018  (a missing or unfinished run fails here, in one line)
    viewer = Viewer(Target.of_run(run_), args.host, port, args.size)
    if viewer.server.get_port() != port:  # taken between the check and viser's start
        viewer.stop()
        raise UserError(f"--port {port}: already in use on {args.host}")
    console = Console(stderr=True)
    viewer.start()
    console.print(
        f"viewing {run_.folder} (step {run_.step}) at {viewer.url} — Ctrl-C to stop",
        soft_wrap=True,
    )
    try:
        viewer.wait()
    except KeyboardInterrupt:
        console.print("viewer stopped")
    finally:
        viewer.stop()
    return 0
