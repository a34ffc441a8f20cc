"""Data-parallel runs under ``torchrun``: the process group, each rank's share of a batch or of
a list of views, and the few collectives the trainer and renderer need.

Outside ``torchrun`` (no ``WORLD_SIZE`` > 1 in the environment) every helper is the identity
of one process, so single-process code paths need no branches of their own.

Randomness is partitioned, not replicated: every rank draws the same global batch from the
same generator (one saved state), then renders only its pieces; each piece's per-sample
jitter comes from a stream keyed by (seed, step, first ray of the piece). So K processes
compute exactly what one process computes with the same pieces, no ray or jitter repeats
across ranks, and a resumed run continues from the one saved generator state.
"""

from __future__ import annotations

import contextlib
import datetime
import os
from collections.abc import Iterator, Sequence
from typing import TypeVar

import numpy as np
import torch
import torch.distributed as dist

from .errors import UserError

T = TypeVar("T")


def launched() -> bool:
    """True when started by ``torchrun`` (or any launcher setting ``WORLD_SIZE``) with > 1
    processes; a ``WORLD_SIZE`` that is not a whole number is a `UserError` naming it."""
    return _env_int("WORLD_SIZE", 1) > 1


def _env_int(name: str, default: int) -> int:
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    if not text.isdigit():
        raise UserError(f"{name}={text}: not a whole number ≥ 0 (set by torchrun)")
    return int(text)


def check_launch_env() -> None:
    """The variables a launcher sets, as `init_process_group` reads them: ``RANK`` in
    0..``WORLD_SIZE``-1, ``LOCAL_RANK`` a number, ``MASTER_ADDR`` and ``MASTER_PORT`` set; one
    `UserError` line naming the first one missing or wrong (not a ``ValueError`` traceback).
    Launch with ``python -m autoint_cli.torchrun``, which sets them all."""
    size = _env_int("WORLD_SIZE", 1)
    for name in ("RANK", "MASTER_ADDR", "MASTER_PORT"):
        if not os.environ.get(name, "").strip():
            raise UserError(
                f"{name}: not set, with WORLD_SIZE={size} (launch with python -m "
                "autoint_cli.torchrun, or unset WORLD_SIZE)"
            )
    if not _env_int("RANK", 0) < size:
        raise UserError(f"RANK={os.environ['RANK']}: must be below WORLD_SIZE={size}")
    _env_int("LOCAL_RANK", 0)
    if not 0 < _env_int("MASTER_PORT", 0) < 65536:
        raise UserError(f"MASTER_PORT={os.environ['MASTER_PORT']}: not a port (1..65535)")


def active() -> bool:
    return dist.is_available() and dist.is_initialized()


def rank() -> int:
    return dist.get_rank() if active() else 0


def world_size() -> int:
    return dist.get_world_size() if active() else 1


def is_main() -> bool:
    """Rank 0, the one process that writes checkpoints, logs and results."""
    return rank() == 0


@contextlib.contextmanager
def session(timeout_minutes: float = 30.0) -> Iterator[None]:
    """Join the process group for the duration of a command when launched by ``torchrun``.

    Gloo carries CPU tensors and NCCL CUDA tensors (one group serves both, so a run on the
    CPU of a GPU machine works too); each rank's CUDA device is ``cuda:LOCAL_RANK``
    (`device.pick_device`). Not launched, or already joined (tests): nothing to do."""
    if not launched() or active():
        yield
        return
    check_launch_env()
    backend = "gloo"
    if torch.cuda.is_available():
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        backend = "cpu:gloo,cuda:nccl"
    dist.init_process_group(backend, timeout=datetime.timedelta(minutes=timeout_minutes))
    try:
        yield
    finally:
        dist.destroy_process_group()


def share_range(n: int, part: int, parts: int) -> tuple[int, int]:
    """The contiguous share [start, end) of ``n`` items for ``part`` of ``parts``: sizes
    differ by at most one, the first ``n % parts`` shares being one longer."""
    base, extra = divmod(n, parts)
    start = part * base + min(part, extra)
    return start, start + base + (part < extra)


def shard(items: Sequence[T], part: int | None = None, parts: int | None = None) -> list[T]:
    """This rank's contiguous share of ``items`` (see `share_range`)."""
    part = rank() if part is None else part
    parts = world_size() if parts is None else parts
    start, end = share_range(len(items), part, parts)
    return list(items[start:end])


def batch_pieces(
    n: int, chunk: int, part: int | None = None, parts: int | None = None
) -> list[tuple[int, int]]:
    """The [start, end) ray ranges this rank renders of a global batch of ``n`` rays: its
    share (`share_range`) cut into chunks of at most ``chunk`` rays. With one process these
    are the plain chunks; K processes give the same pieces as one process exactly when every
    share is a multiple of ``chunk`` or one chunk."""
    part = rank() if part is None else part
    parts = world_size() if parts is None else parts
    if n < parts:
        raise UserError(f"train.rays_per_step {n}: must be ≥ the number of processes ({parts})")
    start, end = share_range(n, part, parts)
    return [(a, min(a + chunk, end)) for a in range(start, end, chunk)]


def piece_seed(seed: int, step: int, start: int) -> int:
    """The seed of the jitter stream of the piece starting at ray ``start`` of step ``step``:
    independent streams per (seed, step, start) by numpy's `SeedSequence` (no host sync, no
    state to save)."""
    state = np.random.SeedSequence(seed, spawn_key=(step, start)).generate_state(1, np.uint64)
    return int(state[0]) >> 1  # 63 bits: a valid manual_seed on every device


class PieceSum(torch.nn.Module):
    """``module`` for data-parallel training whose step gradient is bit-identical to one
    process's: the sum of the pieces' gradients in global piece order.

    One process accumulates its pieces' gradients into ``.grad`` one after another (autograd:
    ``g = g0; g += g1; ...``), in float32. DDP instead adds each rank's local sum and then the
    ranks' sums, another order, whose rounding differs (about 3e-7 after a few steps when a
    rank renders several pieces). So after each piece's backward (`no_sync` exit) its gradients
    are moved out of ``.grad`` into a flat float32 vector [P] (P: number of parameter values);
    after the step's last piece every rank gathers all ranks' vectors [K, max pieces, P] (the
    shares are contiguous in rank order, so rank-major order is global piece order) and sums
    them in that order, as one process would, then divides by K (the trainer scales each
    rank's loss by K, as for DDP's average). Exact when K is a power of two (the scaling by K
    is then exact); otherwise within float32 rounding. Costs K × pieces × P floats of traffic
    per step instead of an all-reduce of P: small for these networks (a few MB a step)."""

    def __init__(self, module: torch.nn.Module):
        super().__init__()
        self.module = module
        self.params = [p for p in module.parameters() if p.requires_grad]
        self.pieces: list[torch.Tensor] = []  # this step's local pieces, [P] each
        with torch.no_grad():  # rank 0's weights everywhere, as DDP starts
            for t in [*self.params, *module.buffers()]:
                dist.broadcast(t.data, src=0)

    def forward(self, *args, **kwargs):
        return self.module(*args, **kwargs)

    def take_piece(self) -> None:
        """Move the gradients of the piece just back-propagated out of ``.grad``."""
        flat = [
            torch.zeros(p.numel(), dtype=torch.float32, device=p.device)
            if p.grad is None
            else p.grad.detach().reshape(-1).float()
            for p in self.params
        ]
        self.pieces.append(torch.cat(flat))
        for p in self.params:
            p.grad = None

    def reduce(self) -> None:
        """Sum all ranks' pieces in global order into ``.grad`` (every rank the same)."""
        local, self.pieces = torch.stack(self.pieces), []  # [n, P]
        counts = torch.zeros(world_size(), dtype=torch.int64)
        counts[rank()] = len(local)
        dist.all_reduce(counts)  # on the CPU: gloo
        most = int(counts.max())
        if len(local) < most:  # all_gather needs equal shapes
            local = torch.cat([local, local.new_zeros(most - len(local), local.shape[1])])
        gathered = [torch.empty_like(local) for _ in range(world_size())]
        dist.all_gather(gathered, local)
        rows = [g[i] for g, n in zip(gathered, counts.tolist()) for i in range(n)]
        total = rows[0].clone()
        for row in rows[1:]:  # one process's order of accumulation, piece by piece
            total += row
        total /= world_size()
        offset = 0
        for p in self.params:
            p.grad = total[offset : offset + p.numel()].view_as(p).to(p.dtype)
            offset += p.numel()


def wrap(model: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """``model`` in a `PieceSum` when the group is active (it broadcasts rank 0's weights;
    gradients are summed over all ranks' pieces in global order, then divided by the number
    of ranks), else ``model`` itself. The trainer renders each piece inside `no_sync`."""
    if not active():
        return model
    return PieceSum(model)


def no_sync(model: torch.nn.Module, sync: bool):
    """Around one piece's forward and backward: with a `PieceSum`, set the piece's gradients
    aside, and after the step's last piece (``sync``) sum every rank's pieces into
    ``.grad``. With a plain model (one process) gradients simply accumulate."""
    if not isinstance(model, PieceSum):
        return contextlib.nullcontext()
    return _piece(model, sync)


@contextlib.contextmanager
def _piece(model: PieceSum, sync: bool) -> Iterator[None]:
    yield
    model.take_piece()
    if sync:
        model.reduce()


def all_sum(values: torch.Tensor) -> torch.Tensor:
    """Element-wise sum over ranks (in place; the tensor itself with one process)."""
    if active():
        dist.all_reduce(values, op=dist.ReduceOp.SUM)
    return values


def all_max(values: list[float]) -> list[float]:
    """Element-wise maximum over ranks of a few flags or numbers (one collective, on the CPU
    via gloo): how ranks agree to stop (any rank's signal or clock stops all)."""
    if not active():
        return list(values)
    t = torch.tensor(values, dtype=torch.float64)
    all_max_(t)
    return t.tolist()


def all_max_(values: torch.Tensor) -> None:
    """In place: the element-wise maximum of ``values`` over ranks (no-op in one process)."""
    if active():
        dist.all_reduce(values, op=dist.ReduceOp.MAX)


def broadcast(obj: T) -> T:
    """Rank 0's ``obj`` on every rank (in-process objects only: never data read from files)."""
    if not active():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def gather(obj: T) -> list[T] | None:
    """Every rank's ``obj`` in rank order on rank 0; None on the other ranks."""
    if not active():
        return [obj]
    out = [None] * world_size() if is_main() else None
    dist.gather_object(obj, out, dst=0)
    return out
