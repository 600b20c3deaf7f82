"""The scenario reference, generated from the schema (:mod:`safetrack.config.schema`): every
key with its type, default and documentation (the model's docstring, and the ``#:`` comment
above a field), so the reference is never written twice. The docs site renders it
(docs/hooks.py); ``python -m safetrack.config.reference`` prints it."""

from __future__ import annotations

import inspect
import re
import typing
from typing import Any

from pydantic import BaseModel

from safetrack.config.schema import Scenario

_FIELD = re.compile(r"^\s+(\w+)\s*:")


def _field_comments(model: type[BaseModel]) -> dict[str, str]:
    """The ``#:`` comments written above each field of a model's class body."""
    try:
        lines = inspect.getsource(model).splitlines()
    except (OSError, TypeError):
        return {}
    out: dict[str, str] = {}
    pending: list[str] = []
    for line in lines:
        stripped = line.strip()
        if stripped.startswith("#:"):
            pending.append(stripped[2:].strip())
            continue
        match = _FIELD.match(line)
        if match and pending:
            out[match.group(1)] = " ".join(pending)
        if stripped and not stripped.startswith("#"):
            pending = []
    return out


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (unions, Annotated, lists)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found: list[type[BaseModel]] = []
    for arg in typing.get_args(annotation):
        found.extend(_models(arg))
    return found


def _type_name(annotation: Any) -> str:
    text = repr(annotation) if not isinstance(annotation, type) else annotation.__name__
    text = text.replace("typing.", "").replace("safetrack.config.schema.", "")
    text = re.sub(r"Annotated\[([^,\[\]]+), [^\]]*\]", r"\1", text)
    return text.replace("NoneType", "None")


def _default(field: Any) -> str:
    if field.is_required():
        return "required"
    value = field.get_default(call_default_factory=True)
    if isinstance(value, BaseModel):
        return "(section)"
    return f"`{value!r}`"


def _doc(model: type[BaseModel]) -> str:
    """The model's own docstring (not one it inherits from pydantic)."""
    doc = model.__dict__.get("__doc__") or ""
    return " ".join(doc.split())


def scenario_reference() -> str:
    """Markdown: one table per section of the scenario, every key."""
    out: list[str] = []
    seen: set[type[BaseModel]] = set()

    def section(title: str, model: type[BaseModel]) -> None:
        if model in seen:
            out.append(f"### `{title}`\n\nAs `{model.__name__}` above.\n")
            return
        seen.add(model)
        comments = _field_comments(model)
        out.append(f"### `{title}` ({model.__name__})\n")
        if _doc(model):
            out.append(_doc(model) + "\n")
        out.append("| key | type | default | meaning |")
        out.append("| --- | --- | --- | --- |")
        nested: list[tuple[str, type[BaseModel]]] = []
        for name, field in model.model_fields.items():
            if field.exclude:
                continue
            note = comments.get(name, field.description or "")
            kinds = _models(field.annotation)
            type_text = (
                " or ".join(k.__name__ for k in kinds) if kinds else _type_name(field.annotation)
            )
            out.append(
                f"| `{name}` | {type_text.replace('|', 'or')} | {_default(field)} | "
                f"{note.replace('|', '/')} |"
            )
            for kind in kinds:
                nested.append((f"{title}.{name}", kind))
        extra = model.model_config.get("extra")
        if extra == "allow":
            out.append("| *(more)* | | | the chosen layer's own parameters |")
        out.append("")
        for path, kind in nested:
            section(path, kind)

    out.append("## Every key\n")
    section("scenario", Scenario)
    return "\n".join(out)


if __name__ == "__main__":
    print(scenario_reference())
