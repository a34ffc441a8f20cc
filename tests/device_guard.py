"""A second device on a CPU-only machine, for catching device-placement bugs in CI.

`on_second_device()` makes ``meta`` behave like an accelerator *with real numbers*: a tensor
moved there (``.to("meta")``, or created with ``device="meta"``) becomes an `OnDevice` — a
wrapper reporting ``device == meta`` around a CPU tensor that holds its values. Every op on
`OnDevice` tensors runs on the CPU copies and wraps its results again, so training, rendering
and evaluation produce the same numbers as on the CPU. What CUDA would refuse is refused:

- an op mixing an `OnDevice` tensor with a non-scalar host tensor raises `MixedDevices`
  (0-dim host tensors pass, as CUDA lets CPU scalars through, and so do host index tensors of
  advanced indexing, which CUDA moves itself); only copies (``copy_``, ``.to``) may cross;
- ``.numpy()`` of an `OnDevice` tensor fails (it needs ``.cpu()`` first), as for CUDA.

``torch.Generator(device="meta")`` does not exist, so the device's generators are CPU ones
(`make_generator` is patched by the tests): random numbers drawn with ``device="meta"`` come
from them and land on the device. Autocast has no meta backend either: within, ``meta``
autocast contexts are the CPU's.
"""

from __future__ import annotations

import contextlib

import torch
from torch.overrides import TorchFunctionMode
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten, tree_map

DEVICE = torch.device("meta")
_CROSSING = {torch.ops.aten.copy_.default, torch.ops.aten._to_copy.default}
# CUDA's advanced indexing takes host index tensors (``x[[0, 2]]`` builds one on the host)
_HOST_INDICES = {
    torch.ops.aten.index.Tensor,
    torch.ops.aten.index_put.default,
    torch.ops.aten.index_put_.default,
    torch.ops.aten._index_put_impl_.default,
}


class MixedDevices(RuntimeError):
    pass


class OnDevice(torch.Tensor):
    """A tensor on `DEVICE` whose values live in the CPU tensor ``inner``."""

    inner: torch.Tensor

    @staticmethod
    def __new__(cls, inner: torch.Tensor):
        out = torch.Tensor._make_wrapper_subclass(
            cls,
            inner.shape,
            strides=inner.stride(),
            dtype=inner.dtype,
            device=DEVICE,
            requires_grad=inner.requires_grad,
        )
        out.inner = inner
        return out

    @property
    def is_meta(self) -> bool:
        # Real numbers live here: Module.load_state_dict's copy into them is real (it goes
        # through the guard), so torch must not warn that copying into meta is a no-op.
        return False

    def __repr__(self) -> str:
        return f"OnDevice({self.inner!r})"

    def __reduce_ex__(self, protocol):  # torch.save: stored as the CPU values
        return self.inner.detach().__reduce_ex__(protocol)

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):
        return _run(func, args, kwargs or {})


def _run(func, args, kwargs):
    checked = (args[0], *args[2:]) if func in _HOST_INDICES else (args, kwargs)
    tensors = [a for a in tree_flatten(checked)[0] if isinstance(a, torch.Tensor)]
    on_device = [a for a in tensors if isinstance(a, OnDevice)]
    if any(a.is_meta and not isinstance(a, OnDevice) for a in tensors):  # values unknown
        raise RuntimeError(f"{func}: a tensor made on {DEVICE} outside the guard (no values)")
    host = [a for a in tensors if not isinstance(a, OnDevice) and a.dim() > 0]
    if on_device and host and func not in _CROSSING:
        shapes = ", ".join(str(tuple(h.shape)) for h in host)
        raise MixedDevices(f"{func}: host tensor(s) {shapes} mixed with {DEVICE} tensors")
    wrap = bool(on_device)
    if "device" in kwargs:
        wrap = torch.device(kwargs["device"]) == DEVICE
        kwargs = {**kwargs, "device": torch.device("cpu")}
    out = func(*tree_map(_inner, args), **tree_map(_inner, kwargs))
    if not wrap:
        return out
    owners = {id(a.inner): a for a in on_device}  # in-place ops return their own argument

    def rewrap(o):
        if not isinstance(o, torch.Tensor):
            return o
        return owners[id(o)] if id(o) in owners else OnDevice(o)

    return tree_map(rewrap, out)


def _inner(x):
    return x.inner if isinstance(x, OnDevice) else x


class _ToDevice(TorchDispatchMode):
    """Routes host ops that target `DEVICE` (factories, ``.to``) through `_run`."""

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if any(issubclass(t, OnDevice) for t in types):
            return NotImplemented  # OnDevice.__torch_dispatch__ handles it
        device = kwargs.get("device")
        if device is not None and torch.device(device) == DEVICE:
            return _run(func, args, kwargs)
        return func(*args, **kwargs)


class _ListIndices(TorchFunctionMode):
    """``x[[0, 2]]``: torch builds that index tensor directly on x's device, out of the guard's
    sight; build it on the host instead (what CUDA does, then copies)."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if func in (torch.Tensor.__getitem__, torch.Tensor.__setitem__):
            index = args[1]
            parts = index if isinstance(index, tuple) else (index,)
            parts = tuple(torch.tensor(p) if isinstance(p, list) else p for p in parts)
            args = (args[0], parts if isinstance(index, tuple) else parts[0], *args[2:])
        return func(*args, **(kwargs or {}))


class _Autocast(torch.autocast):
    def __init__(self, device_type, *args, **kwargs):
        super().__init__("cpu" if device_type == DEVICE.type else device_type, *args, **kwargs)


def _cpu_for_meta(query):
    return lambda device_type="cpu": query("cpu" if device_type == DEVICE.type else device_type)


@contextlib.contextmanager
def on_second_device():
    """Within: `DEVICE` is a working second device (see the module docstring)."""
    saved = torch.autocast, torch.is_autocast_enabled, torch.get_autocast_dtype
    saved_inference = torch.inference_mode
    torch.autocast = _Autocast
    torch.is_autocast_enabled = _cpu_for_meta(saved[1])
    torch.get_autocast_dtype = _cpu_for_meta(saved[2])
    # Wrapper tensors cannot become inference tensors; no_grad computes the same values.
    torch.inference_mode = lambda mode=True: torch.no_grad() if mode else torch.enable_grad()
    try:
        with _ListIndices(), _ToDevice():
            yield DEVICE
    finally:
        torch.autocast, torch.is_autocast_enabled, torch.get_autocast_dtype = saved
        torch.inference_mode = saved_inference
