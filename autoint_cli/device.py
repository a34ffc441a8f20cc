"""Device selection: CUDA when present, then Apple MPS, else CPU; overridable by name."""

from __future__ import annotations

import torch

from .errors import UserError


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: cuda if available, else mps, else cpu. Or explicit: cpu, cuda[:k], mps."""
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise UserError(
            f"device {name!r}: not a device name (use auto, cpu, cuda, cuda:1, mps)"
        ) from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device {name!r}: CUDA is not available on this machine (use auto or cpu)")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UserError(f"device {name!r}: MPS is not available on this machine (use auto or cpu)")
    return dev


def synchronize(device: torch.device) -> None:
    """Wait for queued kernels, so wall-clock timings measure the work itself."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    elif device.type == "mps":
        torch.mps.synchronize()


def keep_freed_memory() -> bool:
    """Let glibc keep freed large blocks for reuse instead of unmapping them (CPU only).

    PyTorch's CPU tensors come from malloc; glibc serves blocks over its mmap threshold (at most
    32 MiB) with fresh mmaps, so every large activation is page-faulted and zeroed anew on each
    step — that can double a CPU training step. Raising the threshold makes malloc reuse them
    (what jemalloc/tcmalloc do). The cost: the process keeps its peak heap. Returns False where
    it does not apply (not glibc).
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(
        libc.mallopt(m_mmap_threshold, 1 << 30) and libc.mallopt(m_trim_threshold, (1 << 31) - 1)
    )
