"""Reading scenarios: YAML files, the built-in scenarios, and pydantic's errors turned into one
line naming the field, the value and the fix."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from safetrack.config.schema import MOVED_KEYS, Scenario
from safetrack.errors import ScenarioError
from safetrack.io.safe_yaml import load_yaml, read_text

#: Sections whose discriminated union puts the variant's tag into error locations.
_UNION_SECTIONS = {
    "robot": {"omni", "lti"},
    "sensing": {"exact", "lidar"},
    "planner": {"fixed", "astar"},
}


def _location(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc]
    if len(parts) >= 2 and parts[1] in _UNION_SECTIONS.get(parts[0], ()):
        del parts[1]
    return ".".join(parts) or "scenario"


def format_validation_error(exc: ValidationError, source: str) -> ScenarioError:
    """The first error of a pydantic validation as a one-line :class:`ScenarioError`."""
    err = exc.errors()[0]
    loc = _location(err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        hint = MOVED_KEYS.get(loc, "remove it or check its spelling")
        return ScenarioError(f"{source}: {loc}", "unknown key", None, hint)
    if err["type"] == "missing":
        return ScenarioError(f"{source}: {loc}", "is required", None, "add it")
    if err["type"] == "union_tag_invalid":
        key = "model" if loc == "robot" else "type"
        expected = err.get("ctx", {}).get("expected_tags", "")
        return ScenarioError(
            f"{source}: {loc}.{key}",
            f"unknown {key} {err['ctx']['tag']!r}",
            None,
            f"choose one of {expected}",
        )
    return ScenarioError(f"{source}: {loc}", msg, err.get("input"), "")


#: Scenario fields set by the loader, not by users (a file that sets them is refused).
INTERNAL_KEYS = ("base_dir", "source")


def parse_scenario(data: Any, source: str = "scenario", base_dir: str | None = None) -> Scenario:
    """Validate a mapping (e.g. loaded YAML) as a :class:`Scenario`; ``base_dir`` is the folder
    relative file names are resolved against."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "must be a mapping of keys to values", type(data).__name__, "")
    for key in INTERNAL_KEYS:
        if key in data:
            raise ScenarioError(
                f"{source}: {key}", "unknown key", None, "it is set by safetrack; remove it"
            )
    if data.get("realistic") is True:
        from safetrack.config.realistic import with_realistic

        data = {**with_realistic(data, keep_given=True), "realistic": True}
    data = {**data, "source": source, "base_dir": base_dir}
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise format_validation_error(exc, source) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    p = Path(path)
    text = read_text(p, ScenarioError, "scenario file")
    data = load_yaml(text, str(p), ScenarioError)
    return parse_scenario(data, p.name, str(p.resolve().parent))


def _builtin_names() -> list[str]:
    """The names of the scenarios shipped with safetrack, in order."""
    entries = sorted(resources.files("safetrack.scenarios").iterdir(), key=lambda e: e.name)
    return [e.name.removesuffix(".yaml") for e in entries if e.name.endswith(".yaml")]


def builtin_scenarios() -> dict[str, str]:
    """Names and one-line descriptions of the scenarios shipped with safetrack."""
    files = resources.files("safetrack.scenarios")
    out = {}
    for name in _builtin_names():
        data = yaml.safe_load(files.joinpath(f"{name}.yaml").read_text())
        out[name] = str(data.get("description", ""))
    return out


def load_builtin(name: str) -> Scenario:
    """A built-in scenario by name (see :func:`builtin_scenarios`); only its own file is read
    (reading every one for the names was 0.07 s of a warm ``safetrack run``)."""
    names = _builtin_names()
    if name not in names:
        raise ScenarioError(
            "--scenario",
            f"no built-in scenario named {name!r}",
            None,
            f"choose one of: {', '.join(names)}",
        )
    text = resources.files("safetrack.scenarios").joinpath(f"{name}.yaml").read_text()
    return parse_scenario(yaml.safe_load(text), name)
