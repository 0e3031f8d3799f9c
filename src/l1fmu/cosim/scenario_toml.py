"""Writing a scenario dict (``Scenario.to_dict`` or a parsed file) as TOML text."""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np


def to_toml(data: dict[str, Any]) -> str:
    """Write a scenario dict (``Scenario.to_dict`` or a parsed file) as TOML text."""
    lines: list[str] = []
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays_of_tables = {k: v for k, v in data.items()
                        if isinstance(v, list) and v and all(isinstance(i, dict) for i in v)}
    for key, value in data.items():
        if key in tables or key in arrays_of_tables or value == []:
            continue
        if isinstance(value, list) and all(isinstance(v, (str, dict)) for v in value):
            lines += [f"{_toml_key(key)} = [", *(f"    {_toml_value(v)}," for v in value), "]"]
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in tables.items():
        _toml_table(lines, [key], value)
    for key, items in arrays_of_tables.items():
        for item in items:
            lines += ["", f"[[{_toml_key(key)}]]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines).strip() + "\n"


def _toml_table(lines: list[str], path: list[str], table: dict[str, Any]) -> None:
    lines += ["", f"[{'.'.join(_toml_key(p) for p in path)}]"]
    subtables = {k: v for k, v in table.items() if isinstance(v, dict)}
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items() if k not in subtables]
    for key, value in subtables.items():
        _toml_table(lines, path + [key], value)


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):  # JSON's escapes are TOML's; DEL must be escaped in TOML too
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) \
            + " }"
    raise TypeError(f"cannot write {value!r} as TOML")
