"""One configuration system for every stage: ``ml_collections.ConfigDict`` + dotted overrides.

Each stage has a ``default_config()`` returning a ConfigDict; users override values with
``key.sub=value`` strings (command line ``--set``), e.g.
``reward.scales.joint_vel=0`` or ``ppo.num_envs=1024``. Values are parsed as JSON when
possible (numbers, true/false, lists, null), else kept as strings. Unknown keys and type
changes are errors that list the valid keys.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from ml_collections import ConfigDict

from moim.errors import ConfigError


def parse_value(text: str) -> Any:
    """``"3"`` -> 3, ``"0.5"`` -> 0.5, ``"true"`` -> True, ``"[1,2]"`` -> [1, 2], else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        if low in ("none", "null"):
            return None
        return text


def flat_items(cfg: ConfigDict, prefix: str = "") -> dict[str, Any]:
    """Every leaf of ``cfg`` by its dotted key."""
    items: dict[str, Any] = {}
    for k, v in cfg.items():
        full = f"{prefix}{k}"
        if isinstance(v, ConfigDict):
            items.update(flat_items(v, full + "."))
        else:
            items[full] = v
    return items


def flat_keys(cfg: ConfigDict, prefix: str = "") -> list[str]:
    """Every leaf key of ``cfg`` in dotted form."""
    return list(flat_items(cfg, prefix))


def apply_overrides(cfg: ConfigDict, overrides: Iterable[str] | dict[str, Any]) -> ConfigDict:
    """Return a copy of ``cfg`` with ``key=value`` overrides applied (dotted keys)."""
    cfg = ConfigDict(cfg.to_dict())  # copy, unlocked
    items = overrides.items() if isinstance(overrides, dict) else (_split(o) for o in overrides)
    for key, value in items:
        if isinstance(value, str) and not isinstance(overrides, dict):
            value = parse_value(value)
        node = cfg
        parts = key.split(".")
        for part in parts[:-1]:
            if part not in node or not isinstance(node[part], ConfigDict):
                raise ConfigError(
                    f"unknown config key {key!r}; valid keys: {', '.join(flat_keys(cfg))}"
                )
            node = node[part]
        leaf = parts[-1]
        if leaf not in node:
            raise ConfigError(
                f"unknown config key {key!r}; valid keys: {', '.join(flat_keys(cfg))}"
            )
        old = node[leaf]
        if isinstance(old, ConfigDict):
            raise ConfigError(f"{key!r} is a group, not a value; set one of its keys")
        node[leaf] = _coerce(key, old, value)
    return cfg


def _split(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise ConfigError(f"override {item!r} must look like key.sub=value")
    k, v = item.split("=", 1)
    return k.strip(), v.strip()


def _coerce(key: str, old: Any, new: Any) -> Any:
    if old is None or new is None:
        return new
    if isinstance(old, bool):
        if not isinstance(new, bool):
            raise ConfigError(f"{key!r} must be true or false, got {new!r}")
        return new
    if isinstance(old, int) and isinstance(new, int) and not isinstance(new, bool):
        return new
    if isinstance(old, int) and isinstance(new, float) and new.is_integer():
        return int(new)  # 1e6 or 2.5e5 for a step count
    if isinstance(old, float) and isinstance(new, (int, float)) and not isinstance(new, bool):
        return float(new)
    if isinstance(old, (list, tuple)) and isinstance(new, (list, tuple)):
        return type(old)(new)
    if isinstance(old, str) and isinstance(new, str):
        return new
    raise ConfigError(f"{key!r} expects {type(old).__name__}, got {new!r}")


def to_dict(cfg: ConfigDict) -> dict[str, Any]:
    """Plain JSON-able dict of a config (for run folders and reference files)."""
    return json.loads(cfg.to_json())
