"""Typed dataclass configs loaded from YAML, with dotted command-line overrides.

Every component of poe is configured by a ``@dataclass``.  Commands compose them,
load a YAML file into them with :func:`load_config`, apply ``key.sub=value``
overrides (values parsed as YAML scalars), and write the resolved config into
their output directory with :func:`save_config`.

Unknown keys and wrong types are ``ValueError`` s that name the key and what was
allowed, e.g.::

    ValueError: unknown key 'train.lrr'; allowed keys of 'train': batch_size, epochs, lr

Dataclasses validate their own values in ``__post_init__`` (with the checks of :mod:`poe.validation`);
a single-field rule can stand on the field itself (``timeout_s: float = number(10.0)``, run by
``check_fields(self, "camera")``), its metadata leaving the field's default and the hash unchanged.

A renamed field keeps loading under its old name: a dataclass lists ``RENAMED_KEYS = {"old": "new"}``
(a class attribute, not a field) and :func:`config_from_dict` maps the old key to the new one with a
``DeprecationWarning``; saved configs only ever contain the new names.
"""

from __future__ import annotations

import dataclasses
import types
import typing
import warnings
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")

__all__ = [
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "save_config",
    "parse_overrides",
    "apply_overrides",
    "config_hash",
    "peek_key",
    "OMIT_IF_DEFAULT",
]


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, key: str) -> Any:
    """Check and convert ``value`` to type ``tp``; ``key`` names it in errors."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, key)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(f"{key!r}: expected {_type_name(tp)}, got {value!r} ({type(value).__name__})")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ValueError(f"{key!r}: expected one of {list(allowed)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"{key!r}: expected a mapping for {tp.__name__}, got {value!r}")
        return config_from_dict(tp, value, _prefix=key)
    if origin in (list, typing.List):
        (arg,) = get_args(tp) or (Any,)
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{key!r}: expected a list, got {value!r}")
        return [_convert(v, arg, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin in (tuple, typing.Tuple):
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{key!r}: expected a sequence, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ValueError(f"{key!r}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, typing.Dict):
        kt, vt = get_args(tp) or (Any, Any)
        if not isinstance(value, dict):
            raise ValueError(f"{key!r}: expected a mapping, got {value!r}")
        return {_convert(k, kt, key): _convert(v, vt, f"{key}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{key!r}: expected bool, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key!r}: expected int, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key!r}: expected float, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{key!r}: expected str, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ValueError(f"{key!r}: expected a path, got {value!r}")
        return Path(value)
    if isinstance(tp, type):
        if not isinstance(value, tp):
            raise ValueError(f"{key!r}: expected {tp.__name__}, got {value!r}")
        return value
    return value


def config_from_dict(cls: type[T], data: dict | None, *, _prefix: str = "") -> T:
    """Build dataclass ``cls`` from a (nested) mapping, checking keys and types.

    Parameters
    ----------
    cls : dataclass type
    data : dict or None
        Missing keys take the dataclass defaults.

    Raises
    ------
    ValueError
        On an unknown key (naming the allowed ones) or a value of the wrong type.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ValueError(f"{_prefix or cls.__name__!r}: expected a mapping, got {data!r}")
    data = _rename_deprecated_keys(cls, data, _prefix)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in data.items():
        full = f"{_prefix}.{key}" if _prefix else str(key)
        if key not in fields:
            where = f"of {_prefix!r}" if _prefix else "at the top level"
            raise ValueError(f"unknown key {full!r}; allowed keys {where}: {', '.join(sorted(fields))}")
        kwargs[key] = _convert(value, hints[key], full)
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{_prefix or cls.__name__}: {exc}") from exc


def _rename_deprecated_keys(cls, data: dict, prefix: str) -> dict:
    """``data`` with the old keys of ``cls.RENAMED_KEYS`` renamed (DeprecationWarning each)."""
    renamed = getattr(cls, "RENAMED_KEYS", None) or {}
    if not any(old in data for old in renamed):
        return data
    data = dict(data)
    for old, new in renamed.items():
        if old not in data:
            continue
        full_old, full_new = (f"{prefix}.{old}", f"{prefix}.{new}") if prefix else (old, new)
        if new in data:
            raise ValueError(f"{full_old!r} is the deprecated name of {full_new!r}; give only {full_new!r}")
        warnings.warn(f"config key {full_old!r} is deprecated; use {full_new!r}", DeprecationWarning, stacklevel=3)
        data[new] = data.pop(old)
    return data


def renamed_attribute(module: str, name: str, renamed: dict[str, str], resolve, message: str) -> Any:
    """For a module's ``__getattr__``: the object now called ``renamed[name]`` (``resolve(new)``),
    with a ``DeprecationWarning`` ``message.format(module=module, name=name, new=new)``; an
    ``AttributeError`` for a name that was not renamed."""
    if name not in renamed:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    new = renamed[name]
    warnings.warn(message.format(module=module, name=name, new=new), DeprecationWarning, stacklevel=3)
    return resolve(new)


#: dataclass field metadata key: a field marked ``{OMIT_IF_DEFAULT: True}`` is left out of
#: :func:`config_to_dict` (and so of :func:`config_hash`) while it holds its default. An opt-in field
#: added this way leaves every existing config's dict, hash and stored attributes unchanged.
OMIT_IF_DEFAULT = "omit_if_default"


def _is_default(f: dataclasses.Field, value: Any) -> bool:
    if f.default is not dataclasses.MISSING:
        return value == f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return value == f.default_factory()  # type: ignore[misc]
    return False


def config_to_dict(cfg: Any) -> Any:
    """Turn a dataclass config (recursively) into plain YAML-safe Python objects.

    Fields marked with :data:`OMIT_IF_DEFAULT` metadata are left out while they hold their default.
    """
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)
                if not (f.metadata.get(OMIT_IF_DEFAULT) and _is_default(f, getattr(cfg, f.name)))}
    if isinstance(cfg, (list, tuple)):
        return [config_to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: config_to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    if hasattr(cfg, "item") and callable(cfg.item):  # numpy scalars
        return cfg.item()
    return cfg


def parse_overrides(overrides: list[str] | tuple[str, ...]) -> list[tuple[list[str], Any]]:
    """Parse ``["a.b=1", "c=[1, 2]"]`` into ``[(["a", "b"], 1), (["c"], [1, 2])]``.

    Values are parsed as YAML (``3e-4`` is a float, ``true`` a bool, ``null`` None).
    """
    parsed = []
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not of the form key.subkey=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise ValueError(f"override {item!r} has an empty key")
        value = yaml.safe_load(raw) if raw.strip() else ""
        if isinstance(value, str) and _looks_like_float(raw.strip()):
            value = float(raw)
        parsed.append((key.split("."), value))
    return parsed


def _looks_like_float(text: str) -> bool:
    # YAML 1.1 reads "3e-4" as a string; users mean a float.
    try:
        float(text)
    except ValueError:
        return False
    return text.lower() not in {"nan", "inf", "-inf", "+inf", "infinity"}


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """Return a copy of mapping ``data`` with dotted ``overrides`` applied."""
    import copy

    out = copy.deepcopy(data) if data else {}
    for path, value in parse_overrides(overrides):
        node = out
        for part in path[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                raise ValueError(f"override {'.'.join(path)!r}: {part!r} is not a mapping")
            node = child
        node[path[-1]] = value
    return out


def load_config(cls: type[T], path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> T:
    """Load dataclass ``cls`` from YAML file ``path`` (or defaults) plus dotted ``overrides``.

    Raises
    ------
    OSError
        If ``path`` does not exist.
    ValueError
        On unknown keys, wrong types, malformed YAML or overrides, or invalid values.
    """
    data: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise OSError(f"config file not found: {path}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    data = apply_overrides(data, overrides)
    return config_from_dict(cls, data)


def peek_key(path: str | Path, key: str) -> Any:
    """The top-level ``key`` of a YAML config file, or None (missing key, unreadable file: the full
    loader reports why). Lets a command choose which config class to load."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    return data.get(key) if isinstance(data, dict) else None


def save_config(cfg: Any, path: str | Path) -> Path:
    """Write the resolved config ``cfg`` (a dataclass) to ``path`` as YAML."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))
    return path


def config_hash(cfg: Any, length: int = 12) -> str:
    """A stable short hash of a config's resolved values (for caches)."""
    import hashlib
    import json

    blob = json.dumps(config_to_dict(cfg), sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]
