"""Typed configs: dataclasses loaded from YAML, overridden from the command line, dumped back
as documented YAML text (written by the caller, through `autoint_cli.fileio`).

Convention (nerfstudio style): a config is a dataclass whose fields carry defaults and a one-line
doc as a trailing comment; sections are nested dataclasses::

    @dataclass
    class Train:
        lr: float = 5e-4  # Adam learning rate
        steps: int = 1000  # optimisation steps

        def validate(self):  # optional: impossible values raise ValueError
            if self.lr <= 0:
                raise ConfigValueError("lr", "must be > 0")

    @dataclass
    class Config:
        train: Train = field(default_factory=Train)  # optimisation

    cfg = load_config(Config, "configs/x.yaml", ["train.lr=1e-3"])  # --set train.lr=1e-3

Every problem is a `UserError` with one line naming the source (the file, or ``--set`` for an
override) and the dotted key, e.g. ``configs/x.yaml: key 'train.lr': expected float, got 'abc'``.
Supported field types: int, float, bool, str, list[T], tuple[T, ...], tuple[T1, T2], dict[str, T],
Optional[T] / T | None, Literal[...], and nested dataclasses. A dataclass with a
``resolve_config(data) -> (cls, data)`` classmethod picks the dataclass to build from its raw
mapping (the run config: the chosen model's section type) and may drop keys it ignores.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import inspect
import io
import math
import os
import textwrap
import tokenize
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from .errors import UserError
from .fileio import read_user_text
from .presets import find_preset

T = TypeVar("T")


class ConfigValueError(ValueError):
    """Raised by a dataclass's ``validate()`` to blame one of its fields: ``key`` is the field
    name (relative to that dataclass); the loader prefixes the section path and the source."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key, self.message = key, message


def load_config(cls: type[T], path: str | os.PathLike | None, overrides: list[str] = ()) -> T:
    """Build ``cls`` from the YAML file at ``path`` (None: defaults only; its ``base:`` chain
    merged, see `read_config`), then apply ``overrides`` (``"key.sub=value"``, value parsed as a
    YAML scalar: ``3``, ``1e-3``, ``true``, ``[1, 2]``, ``null``; anything unparsable stays a
    string). Raises `UserError`."""
    source = str(path) if path is not None else "<defaults>"
    data, origins = read_config(path) if path is not None else ({}, {})
    overridden: set[str] = set()
    for item in overrides:
        key, value = _parse_override(item)
        overridden.update(_assign(data, key, value, item))
    return _Builder(source, overridden, origins).dataclass(cls, data, "")


def read_config(path: str | os.PathLike) -> tuple[dict, dict[str, str]]:
    """The mapping of the YAML file at ``path`` with its ``base:`` chain merged in, and the
    *origins*: the dotted keys whose value came from a base file, each with that file.

    ``base: NAME`` names the config this one starts from: a YAML path relative to this file's
    folder (or absolute) when that file exists, else a preset name (``blender/paper``). The
    base is read the same way (it may have a base of its own), then this file's keys are
    deep-merged over it: mappings merge key by key, any other value (a list, a scalar, null)
    replaces the base's. A missing base or a cycle is a `UserError` naming the file::

        # gpu.yaml: blender/paper with bf16 autocast; every other key as in blender/paper
        base: blender/paper
        train:
          precision: bf16
    """
    try:
        return _read_chain(Path(path), ())
    except RecursionError:
        raise UserError(f"{path}: invalid YAML: nested too deeply") from None


def _read_chain(path: Path, chain: tuple[Path, ...]) -> tuple[dict, dict[str, str]]:
    data = _read_yaml(path)
    if "base" not in data:
        return data, {}
    ref = data.pop("base")
    if not isinstance(ref, str) or not ref.strip():
        expected = "expected a preset name or a YAML path"
        raise UserError(f"{path}: key 'base': {expected}, got {_kind(ref)}")
    base = _base_file(path, ref)
    seen = (*chain, path.resolve())
    if base.resolve() in seen:
        loop = " → ".join(p.name for p in (*seen, base.resolve()))
        raise UserError(f"{path}: base {ref!r}: a cycle ({loop})")
    merged, origins = _read_chain(base, seen)
    for key in _leaves(merged):
        origins.setdefault(key, str(base))
    mine = _leaves(data)
    origins = {
        k: v
        for k, v in origins.items()
        if not any(k == m or k.startswith(m + ".") or m.startswith(k + ".") for m in mine)
    }
    return _deep_merge(merged, data), origins


def _base_file(path: Path, ref: str) -> Path:
    """The file ``base: ref`` of the config ``path`` names (see `read_config`)."""
    relative = path.parent / Path(ref).expanduser()
    if relative.is_file():
        return relative

    preset = find_preset(ref)
    if preset is None:
        raise UserError(
            f"{path}: base {ref!r}: no such file beside it ({relative}) and not a preset name "
            "(`autoint configs` lists them)"
        )
    return preset


def _leaves(data: dict, prefix: str = "") -> list[str]:
    """Dotted keys of the non-mapping values (and empty mappings) of a nested mapping."""
    out = []
    for key, value in data.items():
        dotted = _join(prefix, str(key))
        out += _leaves(value, dotted) if isinstance(value, dict) and value else [dotted]
    return out


def _deep_merge(base: dict, child: dict) -> dict:
    """``child`` over ``base``: mappings merged key by key, any other value replaced."""
    out = dict(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def from_dict(
    cls: type[T], data: dict, source: str = "<config>", overridden: set[str] = frozenset()
) -> T:
    """Build the dataclass ``cls`` from a plain nested ``data`` mapping with all schema checks.

    ``source`` names where the data came from in errors; keys in ``overridden`` (dotted) are
    reported as coming from ``--set`` instead."""
    return _Builder(source, overridden).dataclass(cls, data, "")


def to_dict(obj: Any) -> Any:
    """A dataclass instance as plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def dump_config(obj: Any, header: str = "") -> str:
    """YAML text of a config instance, each field followed by its doc comment; `load_config`
    reads it back to an equal instance. ``header`` (e.g. the run's stamps) is written first as
    ``#`` comment lines. Writing the text is the caller's (`autoint_cli.fileio.write_text`)."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _dump(obj, 0, lines)
    return "\n".join(lines) + "\n"


def field_docs(cls: type) -> dict[str, str]:
    """The doc of each field declaration of the dataclass ``cls``: its trailing ``# comment``,
    continued on the comment lines below it, and the comment lines directly above it (see
    `_comment_docs`), as one line.

    Example (the class must live in a source file)::

        @dataclass
        class Train:
            lr: float = 1e-3  # learning rate, halved
            # every 1000 steps

            # a note on steps
            steps: int = 10  # optimisation steps

        field_docs(Train)  # {'lr': 'learning rate, halved every 1000 steps',
                           #  'steps': 'optimisation steps; a note on steps'}
    """
    # A field's ``metadata={"doc": ...}`` (classes made at run time have no source), then the
    # docs of the dataclasses it inherits fields from.
    fields = dataclasses.fields(cls)
    docs: dict[str, str] = {f.name: f.metadata["doc"] for f in fields if "doc" in f.metadata}
    for base in cls.__mro__[1:]:
        if dataclasses.is_dataclass(base):
            docs = {**field_docs(base), **docs}
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return docs
    docs.update(_comment_docs(textwrap.dedent(source), {f.name for f in fields}))
    return docs


def _comment_docs(source: str, names: set[str]) -> dict[str, str]:
    """The comment docs of the field declarations ``names`` in a class's ``source``: each
    field's trailing comment, then the comment lines directly above it (no blank line between),
    then those directly below it that end at a blank line or any statement but another field's
    declaration (a block between two fields is the lower one's); joined into one line.

        lr: float = 1e-3  # Adam learning rate
        # fp16 adds loss scaling, for GPUs without bf16      (above precision: its doc)
        precision: str = "fp32"  # autocast; fp16 adds loss  (trailing: its doc's start)
        # scaling, for GPUs without bf16                     (below, then a blank line)
    """
    lines = source.splitlines()
    comment_only = {i for i, line in enumerate(lines, 1) if line.lstrip().startswith("#")}
    decls: dict[str, tuple[int, int, str]] = {}  # name → (first line, last line, trailing)
    current, first, trailing = None, 0, ""  # the declaration (maybe over lines) being read
    depth = 0  # bracket nesting: a name inside brackets is never a declaration
    line_start = (tokenize.INDENT, tokenize.DEDENT, tokenize.NEWLINE, tokenize.NL)
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    for i, tok in enumerate(tokens):
        if tok.type == tokenize.OP and tok.string in "([{":
            depth += 1
        elif tok.type == tokenize.OP and tok.string in ")]}":
            depth -= 1
        elif (
            tok.type == tokenize.NAME
            and depth == 0
            and tok.string in names
            and i + 1 < len(tokens)
            and tokens[i + 1].string == ":"
            and tokens[i - 1].type in line_start
        ):
            current, first, trailing = tok.string, tok.start[0], ""
        elif tok.type == tokenize.COMMENT and current is not None and not trailing:
            trailing = tok.string.lstrip("#").strip()
        elif tok.type == tokenize.NEWLINE:
            if current is not None:
                decls[current] = (first, tok.start[0], trailing)
            current = None
    starts = {first for first, _, _ in decls.values()}

    def block(line: int, step: int) -> list[int]:  # comment-only lines from ``line`` on
        out = []
        while line in comment_only:
            out.append(line)
            line += step
        return out

    def text(numbers: list[int]) -> str:
        return " ".join(lines[n - 1].lstrip().lstrip("#").strip() for n in numbers)

    docs = {}
    for name, (first, last, trailing) in decls.items():
        below = block(last + 1, 1)
        if below and below[-1] + 1 in starts:
            below = []  # notes on the next field, not a continuation of this one
        doc = " ".join(filter(None, [trailing, text(below)]))
        note = text(block(first - 1, -1)[::-1])
        word = note.split(" ", 1)[0]
        if doc and (len(word) == 1 or word[1:2].islower()):  # not an acronym (LLFF, NDC)
            note = note[0].lower() + note[1:]  # "the box; clip rays …", not "; Clip rays …"
        if doc or note:
            docs[name] = "; ".join(filter(None, [doc, note]))
    return docs


def describe_fields(cls: type, width: int = 100) -> str:
    """Every field of the config dataclass ``cls`` — sections as headings — with its type,
    default and one-line doc: the text ``autoint train --help`` shows."""
    lines: list[str] = []
    _describe(cls, "", lines, width)
    return "\n".join(lines)


def _describe(cls: type, prefix: str, lines: list[str], width: int) -> None:
    docs, hints = field_docs(cls), typing.get_type_hints(cls)
    defaults = cls()
    for f in dataclasses.fields(cls):
        key, doc = _join(prefix, f.name), docs.get(f.name, "")
        if dataclasses.is_dataclass(hints[f.name]):
            lines += ["", f"{key}:" + (f"  {doc}" if doc else "")]
            _describe(hints[f.name], key, lines, width)
            continue
        default = _scalar(getattr(defaults, f.name))
        head = f"  {key} ({_type_name(hints[f.name])}, default {default})"
        text = f"{head}: {doc}" if doc else head
        lines += textwrap.wrap(text, width, subsequent_indent="      ", break_on_hyphens=False)


# ---------------------------------------------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that rejects a key given twice in one mapping (PyYAML keeps the last
    silently, so a typo'd copy of a section would override the real one)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:  # `? [a, b]`: PyYAML would fail with a TypeError traceback
                raise yaml.constructor.ConstructorError(
                    None, None, f"{_kind(key)} as a key", key_node.start_mark
                ) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def _read_yaml(path) -> dict:
    text = read_user_text(path, "config file")
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:  # PyYAML composes nested collections recursively
        raise UserError(f"{path}: invalid YAML: nested too deeply") from None
    except ValueError as e:  # an integer of more digits than Python converts (4300)
        raise UserError(f"{path}: a number too long to read ({str(e).split(';')[0]})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UserError(f"{where}: invalid YAML: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a mapping of keys at the top, got {_kind(data)}")
    return data


def _parse_override(item: str) -> tuple[str, Any]:
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise UserError(f"--set {item!r}: expected key.sub=value")
    try:
        value = yaml.safe_load(text) if text.strip() else text
    except RecursionError:
        raise UserError(f"--set {key}: value nested too deeply") from None
    except ValueError as e:  # an integer of more digits than Python converts (4300)
        raise UserError(
            f"--set {key}: a number too long to read ({str(e).split(';')[0]})"
        ) from None
    except yaml.YAMLError:
        value = text  # not YAML: keep the raw string, the schema check decides
    return key, value


def _assign(data: dict, key: str, value: Any, item: str) -> list[str]:
    """Set the dotted ``key``; returns the keys this created or replaced (blamed on ``--set``)."""
    node, created = data, [key]
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
            created.append(".".join(parts[: i + 1]))
        if not isinstance(child, dict):
            prefix = ".".join(parts[: i + 1])
            raise UserError(f"--set {item}: key '{prefix}' is not a section")
        node = child
    node[parts[-1]] = value
    return created


def _kind(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return repr(value)


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


class _Builder:
    def __init__(self, source: str, overridden: set[str], origins: dict[str, str] | None = None):
        self.source, self.overridden, self.origins = source, overridden, origins or {}

    def fail(self, key: str, message: str):
        from_set = any(key == k or key.startswith(k + ".") for k in self.overridden)
        base = [  # a key whose value came from a base file blames that file
            f for k, f in self.origins.items() if key == k or key.startswith((k + ".", k + "["))
        ]
        where = "--set" if from_set else base[0] if base else self.source
        raise UserError(f"{where}: key '{key}': {message}" if key else f"{where}: {message}")

    def dataclass(self, cls: type, data: Any, prefix: str) -> Any:
        if not isinstance(data, dict):
            self.fail(prefix, f"expected a mapping of {cls.__name__} keys, got {_kind(data)}")
        resolve = getattr(cls, "resolve_config", None)
        if resolve is not None:  # a schema that depends on the data, e.g. on a `model:` key
            try:
                cls, data = resolve(data)
            except ConfigValueError as e:
                self.fail(_join(prefix, e.key), e.message)
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        for key in data:
            if key not in fields:
                close = difflib.get_close_matches(str(key), fields, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                self.fail(_join(prefix, str(key)), f"unknown key{hint}")
        kwargs = {}
        for name, f in fields.items():
            key = _join(prefix, name)
            if name in data:
                kwargs[name] = self.value(hints[name], data[name], key)
            elif dataclasses.is_dataclass(hints[name]) and f.default is dataclasses.MISSING:
                # A section absent from the file: its defaults, still validated.
                kwargs[name] = self.dataclass(hints[name], {}, key)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                self.fail(key, "missing (no default)")
        obj = cls(**kwargs)
        validate = getattr(obj, "validate", None)
        if callable(validate):
            try:
                validate()
            except ConfigValueError as e:
                self.fail(_join(prefix, e.key), e.message)
            except ValueError as e:
                self.fail(prefix, str(e))
        return obj

    def value(self, tp: Any, v: Any, key: str) -> Any:
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if tp is Any:
            return v
        if dataclasses.is_dataclass(tp):
            return self.dataclass(tp, v, key)
        if origin in (typing.Union, types.UnionType):
            if v is None and type(None) in args:
                return None
            options = [a for a in args if a is not type(None)]
            errors = []
            for a in options:
                try:
                    return self.value(a, v, key)
                except UserError as e:
                    errors.append(e)
            if len(options) == 1:
                raise errors[0]
            self.fail(key, f"expected {_type_name(tp)}, got {_kind(v)}")
        if origin is Literal:
            if v in args and not (
                isinstance(v, bool) and not any(isinstance(a, bool) for a in args)
            ):
                return v
            choices = ", ".join(repr(a) for a in args)
            self.fail(key, f"expected one of {choices}, got {_kind(v)}")
        if tp is bool:
            if isinstance(v, bool):
                return v
            self.fail(key, f"expected bool (true/false), got {_kind(v)}")
        if tp is int:
            if isinstance(v, int) and not isinstance(v, bool):
                return v
            if isinstance(v, float) and v.is_integer():
                return int(v)
            self.fail(key, f"expected int, got {_kind(v)}")
        if tp is float:
            number = None
            if isinstance(v, int | float) and not isinstance(v, bool):
                number = float(v)
            elif isinstance(v, str):
                # PyYAML (YAML 1.1) reads 1e-3 as a string; accept what float() accepts.
                with contextlib.suppress(ValueError):
                    number = float(v)
            if number is None:
                self.fail(key, f"expected float, got {_kind(v)}")
            if not math.isfinite(number):
                self.fail(key, f"expected a finite float, got {v!r}")
            return number
        if tp is str:
            if isinstance(v, str):
                return v
            self.fail(key, f"expected str, got {_kind(v)}")
        if origin in (list, tuple):
            if not isinstance(v, list | tuple):
                self.fail(key, f"expected {_type_name(tp)}, got {_kind(v)}")
            if origin is list or (len(args) == 2 and args[1] is Ellipsis) or not args:
                inner = args[0] if args else Any
                items = [self.value(inner, x, f"{key}[{i}]") for i, x in enumerate(v)]
            else:
                if len(v) != len(args):
                    self.fail(key, f"expected {len(args)} items, got {len(v)}")
                items = [self.value(a, x, f"{key}[{i}]") for i, (a, x) in enumerate(zip(args, v))]
            return items if origin is list else tuple(items)
        if origin is dict:
            if not isinstance(v, dict):
                self.fail(key, f"expected a mapping, got {_kind(v)}")
            kt, vt = args or (Any, Any)
            return {
                self.value(kt, k, key): self.value(vt, x, _join(key, str(k))) for k, x in v.items()
            }
        raise TypeError(f"config field '{key}': unsupported type {_type_name(tp)}")


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _scalar(value: Any) -> str:
    text = yaml.safe_dump(to_dict(value), default_flow_style=True, width=1 << 30)
    text = text.strip()
    return text[: -len("...")].strip() if text.endswith("...") else text


def _dump(obj: Any, indent: int, lines: list[str]) -> None:
    docs = field_docs(type(obj))
    pad = " " * indent
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        doc = docs.get(f.name)
        comment = f"  # {doc}" if doc else ""
        if dataclasses.is_dataclass(value):
            lines.append(f"{pad}{f.name}:{comment}")
            _dump(value, indent + 2, lines)
        else:
            lines.append(f"{pad}{f.name}: {_scalar(value)}{comment}")
