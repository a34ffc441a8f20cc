"""Old spellings of the run config, translated in this one place.

Run folders and checkpoints written before samplers had their own section keep resuming,
rendering and evaluating: their ``config.yaml`` (and the config inside each checkpoint) spell
the sampler as plain keys of the model's section, which `translate` rewrites into the section's
``sampler:`` subsection; `translate_weights` renames the grid sampler's state in old
checkpoints. A config that mixes an old key with a ``sampler:`` subsection is refused, naming
the key and its new spelling.

    field.use_sampler: false          →  field.sampler: {kind: uniform}
    field.sampler: grid               →  field.sampler: {kind: grid}
    field.grid_resolution: 16         →  field.sampler: {kind: grid, resolution: 16}
    nerf.coarse_samples: 64           →  nerf.samples: 64
    nerf.fine_samples: 128            →  nerf.sampler: {kind: coarse-fine, fine: 128}
"""

from __future__ import annotations

import copy

from ..config import ConfigValueError

#: old ``field.<key>`` → the new ``sampler.<key>``, per sampler kind (keys of other kinds were
#: inert and are dropped)
_PAPER = {
    "sampler_width": "width",
    "sampler_layers": "layers",
    "min_section_width": "min_width",
    "sampler_lr_scale": "lr_scale",
}
FIELD_KEYS: dict[str, dict[str, str]] = {
    "uniform": {},
    "paper": _PAPER,
    "quantile": {**_PAPER, "sampler_bins": "bins"},
    "hierarchical": {
        "coarse_sections": "coarse",
        "hierarchical_floor": "floor",
        "min_section_width": "min_width",
    },
    "grid": {
        **{
            f"grid_{k}": k
            for k in (
                "resolution",
                "fraction",
                "bins",
                "every",
                "decay",
                "samples",
                "posts",
                "threshold",
                "span_end",
                "explore",
                "warmup",
                "jitter",
                "floor",
            )
        },  # fmt: skip
        "min_section_width": "min_width",
    },
}
OLD_FIELD_KEYS = {"use_sampler", "sampler"} | {k for keys in FIELD_KEYS.values() for k in keys}
OLD_WEIGHTS = {"density_grid.": "sampler.density."}  # old state-dict prefix → new


def new_spelling(section: str, key: str) -> str:
    """The new spelling of the old key ``section.key`` (for messages)."""
    if section == "nerf":
        return "nerf.samples" if key == "coarse_samples" else "nerf.sampler.fine (coarse-fine)"
    if key == "use_sampler":
        return "field.sampler.kind (uniform for false)"
    if key == "sampler":
        return "field.sampler.kind"
    kinds = [k for k, keys in FIELD_KEYS.items() if key in keys]
    return f"field.sampler.{FIELD_KEYS[kinds[0]][key]} (kind {', '.join(kinds)})"


def _old_keys(data: dict) -> list[tuple[str, str]]:
    """(section, key) of the old keys in a raw run-config mapping, for its own model only."""
    model = data.get("model", "autoint")
    out = []
    field, nerf = data.get("field"), data.get("nerf")
    if model == "autoint" and isinstance(field, dict):
        old = OLD_FIELD_KEYS - ({"sampler"} if isinstance(field.get("sampler"), dict) else set())
        out += [("field", k) for k in field if k in old]
    if model == "nerf" and isinstance(nerf, dict):
        out += [("nerf", k) for k in nerf if k in ("coarse_samples", "fine_samples")]
    return out


def translate(data: dict) -> dict:
    """A raw run-config mapping (a YAML file with its overrides) in the new spelling; itself
    when it has no old key. An old key beside a ``sampler:`` subsection: `ConfigValueError`.

    Example::

        translate({"field": {"sampler": "grid", "grid_resolution": 16, "width": 64}})
        # {'field': {'width': 64, 'sampler': {'kind': 'grid', 'resolution': 16}}}
    """
    old = _old_keys(data)
    if not old:
        return data
    section, key = old[0]
    if isinstance(data[section].get("sampler"), dict):
        raise ConfigValueError(
            f"{section}.{key}",
            f"an old spelling beside {section}.sampler: write it {new_spelling(section, key)}",
        )
    data = copy.deepcopy(data)
    if section == "nerf":
        nerf = data["nerf"]
        if "coarse_samples" in nerf:
            nerf["samples"] = nerf.pop("coarse_samples")
        if "fine_samples" in nerf:
            nerf["sampler"] = {"kind": "coarse-fine", "fine": nerf.pop("fine_samples")}
        return data
    field = data["field"]
    use = field.pop("use_sampler", True)
    kind = "uniform" if use is False else field.pop("sampler", "paper")
    field.pop("sampler", None)
    sampler = {"kind": kind}
    keys = FIELD_KEYS.get(kind, {}) if isinstance(kind, str) else {}
    for old_key in sorted(OLD_FIELD_KEYS - {"use_sampler", "sampler"}):
        if old_key in field:
            value = field.pop(old_key)
            if old_key in keys:
                sampler[keys[old_key]] = value
    field["sampler"] = sampler
    return data


def translate_weights(weights: dict) -> dict:
    """A checkpoint's model state dict with old names renamed (the grid sampler's state)."""
    if not any(k.startswith(tuple(OLD_WEIGHTS)) for k in weights):
        return weights
    out = {}
    for key, value in weights.items():
        for old, new in OLD_WEIGHTS.items():
            if key.startswith(old):
                key = new + key[len(old) :]
        out[key] = value
    return out
