"""One registry of safety layers, shared by scenario files (``safety: {method: NAME, …}``),
``safetrack run --method NAME``, the audit and the bench.

A new layer is one module with a frozen dataclass that has a ``name`` class variable and a
``begin`` method, plus ``@register_layer`` on it.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from pydantic import TypeAdapter, ValidationError

from safetrack.errors import InvalidParameterError, ScenarioError

T = TypeVar("T", bound=type)

_LAYERS: dict[str, type] = {}


def register_layer(cls: T) -> T:
    """Class decorator: make a layer available under ``cls.name``."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__} needs a class variable 'name'")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls.__name__} must be a (frozen) dataclass of its parameters")
    missing = [
        a for a in ("governor_gain", "validate", "begin", "invariants") if not hasattr(cls, a)
    ]
    if missing:
        raise TypeError(
            f"{cls.__name__} lacks {', '.join(missing)} of the SafetyLayer protocol "
            "(subclass safetrack.safety.SetsSetpoint for the defaults of a set-point layer)"
        )
    _LAYERS[name] = cls
    return cls


def layer_names() -> tuple[str, ...]:
    """Names of the registered layers, in registration order."""
    return tuple(_LAYERS)


def layer_class(name: str, field: str = "safety.method") -> type:
    """The layer class registered as ``name``, or an error naming ``field``."""
    if name not in _LAYERS:
        raise ScenarioError(
            field, f"unknown safety layer {name!r}", None, f"choose from {', '.join(_LAYERS)}"
        )
    return _LAYERS[name]


def _accepts_bool(annotation: Any) -> bool:
    return annotation is bool or any(_accepts_bool(a) for a in typing.get_args(annotation))


def make_layer(name: str, params: Mapping[str, Any] | None = None, field: str = "safety") -> Any:
    """Build layer ``name`` from a mapping of its parameters: unknown keys and wrong types are
    errors naming ``field.key``; value ranges are checked by the layer class itself."""
    cls = layer_class(name, field if field.startswith("--") else f"{field}.method")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    values: dict[str, Any] = {}
    for key, raw in (params or {}).items():
        if key not in known:
            raise ScenarioError(
                f"{field}.{key}",
                f"unknown key for safety layer {name!r}",
                None,
                f"its parameters are: {', '.join(sorted(known)) or 'none'}",
            )
        hint = hints[key]
        if isinstance(raw, bool) and not _accepts_bool(hint):
            raise ScenarioError(
                f"{field}.{key}", "a boolean where a number is meant", raw, "write the number"
            )
        try:
            values[key] = TypeAdapter(hint).validate_python(raw)
        except ValidationError as exc:
            msg = exc.errors()[0]["msg"]
            raise ScenarioError(f"{field}.{key}", msg, raw, "") from None
    try:
        return cls(**values)
    except InvalidParameterError as exc:
        raise ScenarioError(f"{field}.{exc.field}", exc.problem, exc.value, exc.fix) from None
