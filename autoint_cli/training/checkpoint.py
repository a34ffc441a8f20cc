"""One-file checkpoints (model, optimiser, scheduler, step, RNG states, config), written
atomically so a crash or kill -9 mid-write never leaves a corrupt "latest" behind.

Checkpoints hold only tensors and plain data (dicts, lists, numbers, strings) and are read with
``torch.load(..., weights_only=True)``: a planted file cannot run code when a run is resumed,
rendered or evaluated."""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import re
import warnings
from pathlib import Path

import torch

from ..config import ConfigValueError, from_dict, to_dict
from ..device import make_generator
from ..errors import UserError
from ..fileio import TEMP_PREFIX, write_atomic
from ..render.registry import model_spec
from ..render.samplers import default_settings, sampler_names
from .config import RunConfig
from .legacy import translate, translate_weights

_NAME = re.compile(r"^step-(\d+)\.pt$")
_GLOBAL = re.compile(r"GLOBAL (\S+)")  # the callable a refused pickle names


def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir, step: int, state: dict, keep: int = 3) -> Path:
    """Write ``checkpoints/step-<step>.pt`` atomically and keep the newest ``keep`` (≥ 1)."""
    if keep < 1:
        raise ValueError(f"keep must be ≥ 1, got {keep}")
    path = _write_state(checkpoint_dir(run_dir) / f"step-{step:08d}.pt", step, state, "checkpoint")
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def save_snapshot(run_dir, index: int, step: int, state: dict) -> Path:
    """Write ``snapshots/snapshot-<index>.pt`` (a checkpoint at a share of the time budget,
    `train.snapshots`) atomically."""
    path = Path(run_dir) / "snapshots" / f"snapshot-{index:03d}.pt"
    return _write_state(path, step, state, "snapshot")


def _write_state(path: Path, step: int, state: dict, what: str) -> Path:
    """``state`` with its ``step``, written atomically to ``path``; a full disk, a file size
    limit or a read-only folder is a one-line `UserError` naming ``path``."""
    buf = io.BytesIO()
    torch.save({**state, "step": step}, buf)
    try:
        write_atomic(path, buf.getvalue())
    except OSError as e:  # disk full, file size limit, read-only folder
        raise UserError(f"{path}: cannot write {what} ({e.strerror or e})") from None
    return path


def list_snapshots(run_dir) -> list[Path]:
    """A run's snapshots (`save_snapshot`), in budget order."""
    folder = Path(run_dir) / "snapshots"
    return sorted(folder.glob("snapshot-[0-9][0-9][0-9].pt")) if folder.is_dir() else []


def list_checkpoints(run_dir) -> list[Path]:
    """Checkpoint files of a run, oldest first."""
    folder = checkpoint_dir(run_dir)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def checkpoint_step(path: str | os.PathLike) -> int:
    """The step a checkpoint file's name says (``step-00000020.pt`` → 20)."""
    return int(_NAME.match(Path(path).name).group(1))


def remove_temporaries(run_dir) -> None:
    """Delete the temp files an interrupted atomic write left in the run folder and its
    checkpoints (call only while holding the run's lock: another writer's temp file is live)."""
    for folder in (Path(run_dir), checkpoint_dir(run_dir)):
        if folder.is_dir():
            for p in folder.glob(TEMP_PREFIX + "*"):
                with contextlib.suppress(OSError):  # best effort: a read-only folder keeps them
                    p.unlink(missing_ok=True)


class CorruptCheckpoint(UserError):
    """A checkpoint file that cannot be read back (truncated, empty, not a torch file)."""


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict:
    """Load a checkpoint safely (tensors and plain data only). Raises `CorruptCheckpoint` for
    a truncated or unreadable file and `UserError` for a foreign or unsafe one."""
    try:
        with warnings.catch_warnings():  # e.g. "pickle protocol 4": the error says enough
            warnings.simplefilter("ignore")
            state = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise UserError(f"{path}: no such checkpoint") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a folder, not a checkpoint") from None
    except pickle.UnpicklingError as e:
        # The weights-only unpickler met something other than tensors and plain data: never
        # an autoint file (we write zip archives), possibly a planted one. Refuse, never skip.
        found = _GLOBAL.search(str(e))
        what = f"it asks to call {found.group(1)}" if found else "not tensors and plain data"
        raise UserError(f"{path}: refused to load: {what} (not an autoint checkpoint)") from None
    except Exception as e:  # noqa: BLE001 — truncated zip, empty file, ...
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0][:60]
        raise CorruptCheckpoint(
            f"{path}: not a readable checkpoint (truncated or corrupt: {reason})"
        ) from None
    if not isinstance(state, dict) or "model" not in state or "step" not in state:
        raise UserError(f"{path}: not an autoint checkpoint (no model/step)")
    return _translated(state)


def _translated(state: dict) -> dict:
    """An old checkpoint in the new spelling (`legacy`): its config and weight names."""
    if isinstance(state.get("model"), dict):
        state["model"] = translate_weights(state["model"])
    if isinstance(state.get("config"), dict):
        with contextlib.suppress(ConfigValueError):  # a mixed config: check_fits names it
            state["config"] = translate(state["config"])
    return state


def load_latest(run_dir, map_location="cpu") -> tuple[Path | None, dict | None, list[str]]:
    """(path, state, notes) of the newest readable checkpoint of a run, (None, None, []) when
    there is none. Truncated newer files are skipped with a note each; if no file is
    readable, the newest one's error is raised."""
    found = list_checkpoints(run_dir)
    notes: list[str] = []
    first_error = None
    for path in reversed(found):
        try:
            state = load_checkpoint(path, map_location)
        except CorruptCheckpoint as e:
            first_error = first_error or e
            notes.append(f"skipped {e}")
            continue
        if notes:
            notes.append(f"using {path.name} (the newest readable checkpoint)")
        return path, state, notes
    if first_error is not None:
        raise UserError(f"{first_error} (and no older readable checkpoint)")
    return None, None, []


def latest_checkpoint(run_dir) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def flatten(data: dict, prefix: str = "") -> dict:
    """A nested config dict as {dotted key: value}."""
    flat = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(flatten(v, key + "."))
        else:
            flat[key] = v
    return flat


def config_differences(old: dict, new: dict, keys=None) -> dict[str, tuple]:
    """{dotted key: (old value, new value)} where two nested config dicts differ; ``keys``:
    only keys starting with one of these prefixes."""
    a, b = flatten(old), flatten(new)
    return {
        key: (a.get(key), b.get(key))
        for key in sorted(a.keys() | b.keys())
        if (keys is None or any(key.startswith(k) for k in keys)) and a.get(key) != b.get(key)
    }


def describe(differences: dict[str, tuple]) -> str:
    """``field.width (16 → 32), train.lr (0.005 → 0.01)``"""
    return ", ".join(f"{k} ({a!r} → {b!r})" for k, (a, b) in differences.items())


def check_fits(path, state: dict, config: dict) -> None:
    """Refuse a checkpoint saved by a model config other than ``config`` (e.g. a foreign run's
    file, or ``--set field.width=32`` on a width-16 run): one line naming the keys. The keys
    compared are the model's (`ModelSpec.checkpoint_keys`: ``model`` and its section)."""

    saved = state.get("config")
    if not isinstance(saved, dict):
        raise UserError(f"{path}: not an autoint checkpoint (no config)")
    keys = model_spec(config["model"]).checkpoint_keys
    if saved.get("model") != config["model"]:
        keys = ("model",)  # another model altogether: its settings say nothing more
    else:
        # a key added since the checkpoint was saved means its default (the behaviour it had
        # then); the sampler's defaults are those of the saved sampler's kind
        defaults = flatten(to_dict(RunConfig(model=config["model"])))
        section = model_spec(config["model"]).key
        sampler = (saved.get(section) or {}).get("sampler") if section else None
        if isinstance(sampler, dict) and sampler.get("kind") in sampler_names():
            prefix = f"{section}.sampler."
            defaults = {k: v for k, v in defaults.items() if not k.startswith(prefix)}
            kind_defaults = to_dict(default_settings(sampler["kind"]))
            defaults.update(flatten({section: {"sampler": kind_defaults}}))
        saved = {**defaults, **flatten(saved)}
    diff = config_differences(saved, config, keys)
    if diff:
        raise UserError(f"{path}: saved with another model config: {describe(diff)}")


def load_weights(module: torch.nn.Module, weights: dict, path, what: str = "model") -> None:
    """``module.load_state_dict(weights)`` with a mismatch as a one-line `UserError`."""
    try:
        module.load_state_dict(weights)
    except (RuntimeError, ValueError, KeyError, TypeError, AttributeError, IndexError) as e:
        first = next((ln.strip() for ln in str(e).splitlines()[1:] if ln.strip()), str(e))
        raise UserError(f"{path}: {what} state does not fit this config ({first[:120]})") from None


def non_finite(weights: dict) -> list[str]:
    """Names of the floating-point tensors in a state dict that hold NaN or ±inf."""
    return [
        k
        for k, t in weights.items()
        if torch.is_tensor(t) and t.is_floating_point() and not bool(torch.isfinite(t).all())
    ]


def require_finite(path, weights: dict) -> None:
    bad = non_finite(weights)
    if bad:
        raise UserError(
            f"{path}: weights are not finite (NaN/inf in {bad[0]}"
            + (f" and {len(bad) - 1} more" if len(bad) > 1 else "")
            + "): the run diverged; retrain with a lower train.lr"
        )


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate_checkpoint(path, state: dict, config: dict, device="cpu", resume=False) -> None:
    """Check every field of a checkpoint against the run config ``config`` before any of it is
    used (resume, render, eval): one `UserError` line naming the file and the field. The model's
    weights are compared, name by name, with the shapes and dtypes of ``config``'s model built
    on the meta device (no memory): a missing, extra or mis-shaped tensor, or a list or string
    in place of the weights, is refused here rather than deep inside ``load_state_dict``. The
    training state (optimizer, scheduler, RNG states, step, timings) is checked where present;
    render and eval need only ``model`` and ``step``; ``resume``: the training state must be
    there too (a resume restores it), the optimiser's holding one entry per weight."""

    check_fits(path, state, config)
    step = state.get("step")
    if not isinstance(step, int) or isinstance(step, bool) or not 0 <= step < 2**63:
        raise UserError(f"{path}: step: {step!r} is not a step number (a whole number ≥ 0)")
    weights = state.get("model")
    if not isinstance(weights, dict) or not all(torch.is_tensor(t) for t in weights.values()):
        raise UserError(f"{path}: model: not a set of named weight tensors")
    with torch.device("meta"):
        cfg = from_dict(RunConfig, config)
        model = model_spec(cfg.model).model(cfg)
        expected = model.state_dict()
    missing = [k for k in expected if k not in weights]
    extra = [k for k in weights if k not in expected]
    wrong = [
        k
        for k, t in expected.items()
        if k in weights and (weights[k].shape != t.shape or weights[k].dtype != t.dtype)
    ]
    for what, names in (("missing", missing), ("unexpected", extra)):
        if names:
            more = f" and {len(names) - 1} more" if len(names) > 1 else ""
            raise UserError(f"{path}: model: {what} weight {names[0]}{more}")
    if wrong:
        k = wrong[0]
        raise UserError(
            f"{path}: model: {k} is {tuple(weights[k].shape)} {weights[k].dtype}, this config "
            f"needs {tuple(expected[k].shape)} {expected[k].dtype}"
        )
    require_finite(path, weights)
    for key in ("train_seconds", "train_cpu_seconds"):
        value = state.get(key, 0.0)
        if not _is_number(value) or not 0 <= value < float("inf"):
            raise UserError(f"{path}: {key}: {value!r} is not a time in seconds (finite, ≥ 0)")
    if not isinstance(state.get("history", []), list):
        raise UserError(f"{path}: history: not a list")
    training = ("optimizer", "scheduler", "generator", "torch_rng")
    missing = [k for k in training if k not in state] if resume else []
    if missing:
        raise UserError(f"{path}: {missing[0]}: missing (a resume restores it)")
    for key in ("optimizer", "scheduler", "scaler"):
        if key in state and not isinstance(state[key], dict):
            raise UserError(f"{path}: {key}: not a state dict")
    if resume:
        _check_optimizer(path, state["optimizer"], sum(1 for _ in model.parameters()))
    rngs = (("generator", torch.device(device)), ("torch_rng", torch.device("cpu")))
    for key, where in rngs:
        if key not in state:
            continue
        value = state[key]
        try:
            if not torch.is_tensor(value) or value.dtype != torch.uint8:
                raise TypeError
            make_generator(where, 0).set_state(value)  # the generator the trainer makes
        except (TypeError, RuntimeError, ValueError):
            raise UserError(
                f"{path}: {key}: not the random-number state of a {where.type} generator"
            ) from None


def _check_optimizer(path, opt: dict, n_weights: int) -> None:
    """An optimiser state dict shaped as torch writes it: ``param_groups`` a list of groups
    whose ``params`` together number the model's ``n_weights``, ``state`` a dict."""
    groups = opt.get("param_groups")
    ok = isinstance(groups, list) and groups and isinstance(opt.get("state"), dict)
    ok = ok and all(isinstance(g, dict) and isinstance(g.get("params"), list) for g in groups)
    count = sum(len(g["params"]) for g in groups) if ok else None
    if count != n_weights:
        raise UserError(
            f"{path}: optimizer: not the state of this model's optimiser "
            f"({'no parameter groups' if count is None else f'{count} weights'}, the model has "
            f"{n_weights})"
        )
