"""``autoint view``: a web viewer of a run on viser (the optional ``[viewer]`` extra).

Modules: `cameras` (the browser's camera ↔ this package's camera-to-world, preview sizes,
keyframe paths), `frames` (one frame of a model at a camera: colours, depth, evaluations per
ray, error against a view's ground truth), `inspector` (one ray's density, posts and section
weights), `server` (the viser page: controls, the render worker, camera paths, live training).
Only `server` imports viser; `require_viser` names the extra when it is missing.
"""

from __future__ import annotations

from ..errors import UserError


def require_viser():
    """The ``viser`` module, or a `UserError` naming the extra that installs it."""
    try:
        import viser
    except ImportError:
        raise UserError(
            "the viewer needs viser: pip install 'autoint[viewer]' (or pip install viser)"
        ) from None
    return viser
