"""Typed run configs (frozen dataclasses, dotted overrides, strict JSON round trips): the
library lives in the leaf layer (``envs/typed_config.py``, which the envs use too); this is
the name the jobs import."""

from __future__ import annotations

from envs.typed_config import (
    ConfigError,
    apply_overrides,
    describe,
    from_dict,
    is_config,
    load_json,
    parse_overrides,
    replace,
    save_json,
    to_dict,
    to_json,
)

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
