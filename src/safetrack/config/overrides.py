"""``--set key.sub=value``: the command line's overrides of a scenario's keys (``run``,
``audit``, ``bench``, ``barn``), parsed and applied to a scenario's plain data before it is
validated — so a bad key or value is refused by the schema, with its name."""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import Any

import yaml

from safetrack.errors import ScenarioError


def parse_override(text: str) -> tuple[str, Any]:
    """``key.sub=value`` with a YAML value (numbers, booleans, lists)."""
    if "=" not in text:
        raise ScenarioError(
            "--set", "must look like key.subkey=value", text, "e.g. --set sensing.noise_std=0.05"
        )
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    return key.strip(), value


def apply_overrides(template: dict[str, Any], overrides: Iterable[tuple[str, Any]]) -> dict:
    """A copy of ``template`` with each (dotted key, value) set, sections made as needed."""
    data = copy.deepcopy(template)
    for key, value in overrides:
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError("--set", f"{key}: {part} is not a section", None, "")
        node[parts[-1]] = value
    return data
