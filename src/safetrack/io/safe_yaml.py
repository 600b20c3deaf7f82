"""Reading text and YAML that someone else wrote: UTF-8 only, bounded in size, nesting and
alias expansion, every refusal one line naming the file and the fix.

PyYAML's ``safe_load`` builds only plain data, but an alias bomb (a few lines whose aliases
expand to billions of nodes) or deep nesting still hangs or crashes whatever walks the result;
the document is composed first and measured before anything is built from that node.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from safetrack.errors import SafetrackError

#: Limits for scenario and map YAML: far above any real file, far below harm.
MAX_BYTES = 10_000_000
MAX_DEPTH = 64
MAX_NODES = 1_000_000


def read_text(path: Path, error: type[SafetrackError], what: str = "file") -> str:
    """The file's text, decoded as UTF-8; ``error`` (field = the path) for a missing, unreadable,
    too large or non-UTF-8 file."""
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise error(
                str(path),
                f"{what} is {size / 1e6:.1f} MB, over the {MAX_BYTES / 1e6:.0f} MB limit",
                None,
                "is this the right file?",
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(str(path), f"{what} not found", None, "check the path") from None
    except IsADirectoryError:
        raise error(str(path), f"{what} is a folder", None, "give a file") from None
    except OSError as exc:
        raise error(str(path), f"{what} cannot be read ({exc.strerror})", None, "") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            str(path),
            f"{what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})",
            None,
            "save it as UTF-8 text",
        ) from None


def load_yaml(text: str, source: str, error: type[SafetrackError]) -> Any:
    """``yaml.safe_load`` of ``text`` after checking its nesting depth and the number of nodes
    its aliases expand to; ``error`` (field = ``source``) for malformed or oversized YAML."""
    loader = yaml.SafeLoader(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise error(
                source, f"YAML nested more than {MAX_DEPTH} levels deep", None, "flatten it"
            ) from None
        if node is None:
            return None
        depth, nodes = _measure(node)
        if depth < 0:
            raise error(
                source, "YAML refers to itself (a recursive alias)", None, "remove the alias"
            )
        if depth > MAX_DEPTH:
            raise error(
                source, f"YAML nested more than {MAX_DEPTH} levels deep", None, "flatten it"
            )
        if nodes > MAX_NODES:
            raise error(
                source,
                f"YAML expands to over {MAX_NODES:,} values (aliases)",
                None,
                "write the values out, without aliases that multiply",
            )
        # Built from the node already composed and measured: the text is parsed once.
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise error(source, f"malformed YAML{where}: {problem}", None, "") from None
    finally:
        loader.dispose()


def _measure(root: yaml.Node) -> tuple[int, int]:
    """(nesting depth, node count with every alias expanded), stopping early past the limits;
    (-1, -1) for a node that contains itself."""
    sizes: dict[int, int] = {}
    depths: dict[int, int] = {}
    visiting: set[int] = set()
    # Iterative post-order walk over the node graph (aliases share nodes; a node that contains
    # itself is a cycle, whose expansion is infinite).
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if key in sizes:
            continue
        children = _children(node)
        if done:
            visiting.discard(key)
            sizes[key] = min(1 + sum(sizes[id(c)] for c in children), MAX_NODES + 1)
            depths[key] = 1 + max((depths[id(c)] for c in children), default=0)
            if depths[key] > MAX_DEPTH:
                return depths[key], sizes[key]
            continue
        if key in visiting:
            return -1, -1
        visiting.add(key)
        stack.append((node, True))
        for child in children:
            if id(child) in visiting:
                return -1, -1
            if id(child) not in sizes:
                stack.append((child, False))
    return depths[id(root)], sizes[id(root)]


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []
