"""Device selection: CUDA when present, then Apple MPS, else CPU; overridable by name. Also
device-resident random generators and the training precision context."""

from __future__ import annotations

import contextlib
import os

import torch

from .errors import UserError


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: ``cuda:<LOCAL_RANK or 0>`` if available, else mps, else cpu. Or explicit: cpu,
    cuda[:k], mps. CUDA devices always come back with an index (``cuda`` → ``cuda:<LOCAL_RANK
    or 0>``: each torchrun process its own GPU), and an index past the visible devices is a
    one-line error rather than a failure at the first ``.to``.
    """
    if name == "auto":
        if torch.cuda.is_available():
            return _cuda(_local_rank(), "auto")
        if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda", "mps"):
        raise UserError(f"device {name!r}: not a device name (use auto, cpu, cuda, cuda:1, mps)")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(
                f"device {name!r}: CUDA is not available on this machine (use auto or cpu)"
            )
        return _cuda(_local_rank() if dev.index is None else dev.index, name)
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UserError(f"device {name!r}: MPS is not available on this machine (use auto or cpu)")
    return dev


def _local_rank() -> int:
    """This process's index on its node under torchrun (``LOCAL_RANK``), else 0."""
    rank = os.environ.get("LOCAL_RANK", "0")
    if not rank.isdigit():
        raise UserError(f"LOCAL_RANK={rank!r}: not a CUDA device index")
    return int(rank)


def _cuda(index: int, name: str) -> torch.device:
    count = torch.cuda.device_count()
    if not 0 <= index < count:
        raise UserError(
            f"device {name if name != 'auto' else f'cuda:{index}'}: "
            f"only {count} CUDA device(s) visible"
        )
    return torch.device("cuda", index)


def make_generator(device: torch.device, seed: int) -> torch.Generator:
    """A seeded generator on ``device``, so random draws need no host→device copy. On the CPU
    it is the same stream as ``torch.Generator().manual_seed(seed)`` (CPU results unchanged)."""
    return torch.Generator(device=device).manual_seed(seed)


def precision_context(device: torch.device, precision: str):
    """The autocast context of one training render: ``bf16``/``fp16`` autocast, else none.

    ``fp16`` needs a `torch.amp.GradScaler` on the loss (see the trainer); ``bf16`` does not.
    Disabled autocast is a plain null context, so devices without autocast support work too.
    """
    if precision not in ("bf16", "fp16"):
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return torch.autocast(device.type, dtype=dtype)


def configure_matmul(device: torch.device) -> None:
    """Keep TF32 off for fp32 matmuls and convolutions on CUDA (PyTorch's default for matmuls,
    set explicitly since containers and other libraries flip it). TF32 keeps 10 mantissa bits:
    the integral render takes Φ(t_{i+1}) − Φ(t_i) at adjacent posts, a difference of nearly
    equal numbers, and TF32's ~1e-3 relative error in Φ would swamp it and trip the ΔΦ
    cancellation guard. Autocast (bf16/fp16) regions are unaffected: they choose their own."""
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False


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
