"""Typed run configs: frozen dataclasses, dotted overrides, strict JSON round trips.

A leaf package (standard library only), so that ``envs`` and ``s2e_jax`` share it;
``s2e_jax.config`` re-exports it for the jobs.

Every command and experiment is configured by one frozen dataclass tree whose defaults are the
paper's numbers. Overrides come from the command line as ``key.sub=value`` or
``--key.sub value``; an unknown key or a value of the wrong type raises :class:`ConfigError`
naming the key, before anything is compiled. The resolved config is written as JSON into the
run folder and into every checkpoint, and :func:`from_dict` rebuilds it from that JSON alone.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import pathlib
import types
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A config key that does not exist, or a value of the wrong type."""


def is_config(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj)


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as a JSON-ready dict (tuples become lists)."""

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


def to_json(cfg: Any) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=False)


def save_json(cfg: Any, path: str | pathlib.Path) -> pathlib.Path:
    """Write the resolved config atomically."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(to_json(cfg) + "\n")
    tmp.replace(path)
    return path


def load_json(cls: type[T], path: str | pathlib.Path) -> T:
    """Rebuild a config of type ``cls`` from a JSON file written by :func:`save_json`."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid JSON ({e})") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config ({e})") from None
    try:
        return from_dict(cls, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def _hints(cls) -> dict[str, Any]:
    return get_type_hints(cls)


def _suggest(key: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, list(options), n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"{hint} (known: {', '.join(sorted(options))})"


def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _check(tp, value: Any, key: str) -> Any:
    """Validate (and normalise) a JSON-like ``value`` against the annotation ``tp``."""
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, prefix=key + ".")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{key}: {value!r} is not one of {list(get_args(tp))}")
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: {value!r} fits none of {tp}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} items, got {len(value)}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_check(a, v, f"{key}[{i}]") for i, (a, v) in pairs)
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected bool, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected int, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected float, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected str, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported config type {_type_name(tp)}")


def from_dict(cls: type[T], data: Mapping[str, Any], *, prefix: str = "") -> T:
    """Strictly build ``cls`` from a mapping; unknown keys and wrong types raise ConfigError."""
    if not isinstance(data, Mapping):
        where = prefix.rstrip(".") or cls.__name__
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    data = _migrate(cls, data)
    unknown = [k for k in data if k not in names]
    if unknown:
        k = unknown[0]
        raise ConfigError(f"unknown config key {prefix}{k!s}{_suggest(k, names)}")
    kwargs = {k: _check(hints[k], v, prefix + k) for k, v in data.items()}
    return cls(**kwargs)


def _migrate(cls, data: Mapping[str, Any]) -> Mapping[str, Any]:
    """Keys a config class has moved (its ``MOVED = {old key: "section.key"}``) put where
    they live now, so a config saved before the move still loads."""
    moved = getattr(cls, "MOVED", {})

    def old(k: str, v: Any) -> bool:   # a value became a section of its own name: a mapping
        return k in moved and not (moved[k].startswith(k + ".") and isinstance(v, Mapping))

    if not any(old(k, v) for k, v in data.items()):
        return data
    out: dict[str, Any] = {k: v for k, v in data.items() if not old(k, v)}
    for k, v in data.items():
        if old(k, v):
            *path, leaf = moved[k].split(".")
            node = out
            for part in path:
                node[part] = dict(node.get(part, {}))
                node = node[part]
            node.setdefault(leaf, v)        # the new place wins if both are given
    return out


def _parse_str(tp, text: str, key: str) -> Any:
    """Parse a command-line string into a value of annotation ``tp``."""
    origin = get_origin(tp)
    low = text.strip().lower()
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if type(None) in args and low in ("none", "null"):
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _parse_str(a, text, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0])
    if origin is Literal:
        if text in get_args(tp):
            return text
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        return _check(tp, value if isinstance(value, (str, int, float, bool)) else text, key)
    if origin is tuple:
        args = get_args(tp)
        try:
            value = json.loads(text)
            if not isinstance(value, list) and len(args) == 2 and args[1] is Ellipsis:
                value = [value]
            return _check(tp, value, key)
        except json.JSONDecodeError:
            pass
        if text.startswith("[") and text.endswith("]"):   # [a,b] without JSON's quotes
            text = text[1:-1]
        parts = [p.strip() for p in text.split(",") if p.strip()]
        variadic = len(args) == 2 and args[1] is Ellipsis
        if not variadic and len(parts) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} items, got {len(parts)}")
        return tuple(_parse_str(args[0] if variadic else args[i], p, f"{key}[{i}]")
                     for i, p in enumerate(parts))
    if tp is bool:
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}: expected bool (true/false), got {text!r}")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{key}: expected int, got {text!r}") from None
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"{key}: expected float, got {text!r}") from None
    if tp is str:
        return text
    if dataclasses.is_dataclass(tp):
        raise ConfigError(f"{key} is a section, not a value; set one of its keys ({key}.<name>)")
    return _check(tp, json.loads(text), key)


def replace(cfg: T, key: str, text_or_value: Any, *, _prefix: str = "") -> T:
    """Return ``cfg`` with the dotted ``key`` set; strings are parsed by the field's type."""
    head, _, rest = key.partition(".")
    names = [f.name for f in dataclasses.fields(cfg)]
    full = _prefix + head
    moved = getattr(type(cfg), "MOVED", {})
    if head in moved and (head not in names or (not rest and moved[head].startswith(head + "."))):
        raise ConfigError(f"config key {_prefix}{key} is now {_prefix}{moved[head]}"
                          f"{('.' + rest) if rest else ''}")
    if head not in names:
        raise ConfigError(f"unknown config key {_prefix}{key}{_suggest(head, names)}")
    current = getattr(cfg, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{full} is a value, not a section: cannot set {_prefix}{key}")
        new = replace(current, rest, text_or_value, _prefix=full + ".")
    elif isinstance(text_or_value, str):
        new = _parse_str(_hints(type(cfg))[head], text_or_value, full)
    else:
        new = _check(_hints(type(cfg))[head], text_or_value, full)
    return dataclasses.replace(cfg, **{head: new})


def parse_overrides(args: Sequence[str]) -> list[tuple[str, str]]:
    """``["a.b=1", "--c.d", "2", "--e=3"]`` -> ``[("a.b","1"), ("c.d","2"), ("e","3")]``."""
    out: list[tuple[str, str]] = []
    i = 0
    while i < len(args):
        a = args[i]
        if a.startswith("--"):
            body = a[2:]
            if "=" in body:
                k, v = body.split("=", 1)
            else:
                if i + 1 >= len(args):
                    raise ConfigError(f"override --{body} has no value")
                k, v = body, args[i + 1]
                i += 1
        elif "=" in a:
            k, v = a.split("=", 1)
        else:
            raise ConfigError(f"cannot read override {a!r}: use key=value or --key value")
        if not k:
            raise ConfigError(f"empty key in override {a!r}")
        out.append((k.replace("-", "_"), v))
        i += 1
    return out


def apply_overrides(cfg: T, args: Sequence[str]) -> T:
    """Apply command-line overrides to ``cfg`` (see :func:`parse_overrides`).

    A list-valued key given several times collects the values (``--policy a --policy b``).
    """
    seen: set[str] = set()
    for k, v in parse_overrides(args):
        prev = _get(cfg, k) if k in seen else None
        cfg = replace(cfg, k, v)
        if isinstance(prev, tuple):
            cfg = replace(cfg, k, prev + _get(cfg, k))
        seen.add(k)
    return cfg


def _get(cfg: Any, key: str) -> Any:
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def describe(cfg: Any, prefix: str = "") -> list[tuple[str, str, Any]]:
    """Flat ``(dotted_key, type_name, default)`` rows, for ``--help``."""
    rows = []
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            rows += describe(v, prefix + f.name + ".")
        else:
            rows.append((prefix + f.name, _type_name(hints[f.name]), v))
    return rows


__all__ = [
    "ConfigError",
    "apply_overrides",
    "describe",
    "from_dict",
    "is_config",
    "load_json",
    "parse_overrides",
    "replace",
    "save_json",
    "to_dict",
    "to_json",
]
