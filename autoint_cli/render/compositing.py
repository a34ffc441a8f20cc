"""Piecewise-constant volume rendering (supplement Eq. 8–12).

All functions are pure and batched over rays; shapes are documented per argument.

Transmittance is computed in log space, T_i = exp(−Σ_{j<i} τ_j), so that opaque sections
(τ ≈ 10⁴) produce exact zeros instead of NaN/Inf or underflow garbage, and gradients stay finite.
"""

from __future__ import annotations

import torch
from torch import Tensor


def weights_from_optical_depth(tau: Tensor) -> tuple[Tensor, Tensor]:
    """Compositing weights of sections with optical depths ``tau``.

    tau: Tensor  # [n_rays, N], ≥ 0
    Returns ``w`` [n_rays, N] = T_i·(1 − e^(−τ_i)) and the transmittance left after the last
    section, ``T_end`` [n_rays] (what the background receives).

    Example::

        >>> w, t_end = weights_from_optical_depth(torch.tensor([[0.0, 1e4, 5.0]]))
        >>> w  # the opaque second section takes everything
        tensor([[0., 1., 0.]])
    """
    # Exclusive cumsum by shifting, not by subtraction: (Σ − τ) would cancel catastrophically
    # once an opaque τ ≈ 1e4 enters the running sum.
    zeros = torch.zeros_like(tau[..., :1])
    log_t = -torch.cumsum(torch.cat([zeros, tau], dim=-1), dim=-1)  # [n_rays, N+1]
    trans = torch.exp(log_t)
    alpha = -torch.expm1(-tau)  # 1 − e^(−τ), accurate for small τ
    return trans[..., :-1] * alpha, trans[..., -1]


def composite(
    w: Tensor,
    rgb: Tensor,
    t_end: Tensor,
    background: Tensor | float | None,
    t_mid: Tensor | None = None,
) -> dict[str, Tensor]:
    """Composite per-section colours.

    w: Tensor  # [n_rays, N] weights
    rgb: Tensor  # [n_rays, N, 3] section colours
    t_end: Tensor  # [n_rays] transmittance after the last section
    background: a colour [3] / [n_rays, 3], a scalar, or None (no background: black)
    t_mid: Tensor  # [n_rays, N] section midpoints, for the expected depth (optional)
    Returns ``rgb`` [n_rays, 3], ``acc`` [n_rays] (opacity Σw) and ``depth`` [n_rays] when
    ``t_mid`` is given (expected termination distance, normalised by the opacity).
    """
    color = add_background((w.unsqueeze(-1) * rgb).sum(-2), t_end, background)
    out = {"rgb": color, "acc": w.sum(-1)}
    if t_mid is not None:
        out["depth"] = (w * t_mid).sum(-1) / out["acc"].clamp_min(1e-10)
    return out


def add_background(color: Tensor, transmittance: Tensor, background) -> Tensor:
    """What the background adds behind the volume: ``color + T·background``.

    color: Tensor  # [n_rays, 3] composited section colours
    transmittance: Tensor  # [n_rays] light left after the last section
    background: a colour [3] / [n_rays, 3], a scalar, or None (black: nothing added)
    """
    if background is None:
        return color
    bg = torch.as_tensor(background, dtype=color.dtype, device=color.device)
    return color + transmittance.unsqueeze(-1) * bg


def background_rows(background, index):
    """The background of the rays ``index`` selects (an index tensor or a slice): a per-ray
    background [n_rays, 3] is indexed, a shared one ([3], a scalar or None) is returned as is."""
    if torch.is_tensor(background) and background.dim() == 2:
        return background[index]
    return background


def safe_divide(num: Tensor, den: Tensor, eps: float = 1e-10) -> Tensor:
    """num / den with den clamped away from zero (den ≥ 0 here: section lengths)."""
    return num / den.clamp_min(eps)
