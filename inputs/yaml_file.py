"""YAML from a file nobody vouched for.

PyYAML's safe loader refuses arbitrary objects but not size: a few hundred bytes of
nested aliases expand to billions of nodes (the "billion laughs"), and deep nesting
exhausts Python's recursion. Here a file is read only up to ``MAX_FILE_BYTES``, must be
UTF-8, and its node graph may nest at most ``MAX_DEPTH`` deep, use at most
``MAX_ALIASES`` aliases and expand to at most ``MAX_NODES`` nodes. Every error names the
file (and the line where there is one).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

MAX_FILE_BYTES = 1 << 20
"""1 MiB: a 250-vehicle scenario is about 30 kB."""
MAX_DEPTH = 64
MAX_ALIASES = 256
MAX_NODES = 200_000
"""Nodes after expanding aliases."""


class InputFileError(ValueError):
    """A file that cannot be taken; the message names it."""

    def __init__(self, file: str, message: str, line: int | None = None) -> None:
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {message}")
        self.file, self.line, self.message = file, line, message


def read_text(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES) -> str:
    """The file's text; refused when it is not a readable regular file, is larger than
    ``max_bytes`` or is not UTF-8."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(max_bytes + 1)
    except IsADirectoryError:
        raise InputFileError(str(p), "is a directory, expected a file") from None
    except OSError as exc:
        raise InputFileError(str(p), f"cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputFileError(str(p), f"larger than {max_bytes} bytes; not read further")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            str(p), f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None


class _Loader(yaml.SafeLoader):
    """The safe loader, counting depth and aliases while it composes."""

    def __init__(self, stream: str, file: str) -> None:
        super().__init__(stream)
        self.file = file
        self.depth = 0
        self.aliases = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise self._limit(f"more than {MAX_ALIASES} aliases")
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                raise self._limit(f"nested deeper than {MAX_DEPTH} levels")
            node: yaml.Node | None = super().compose_node(parent, index)
            return node
        finally:
            self.depth -= 1

    def _limit(self, what: str) -> InputFileError:
        mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
        return InputFileError(self.file, f"refused: {what}", mark.line + 1)


def _expanded_size(root: yaml.Node, file: str) -> None:
    """Refuse a graph whose aliases expand past ``MAX_NODES`` (sizes memoised per node,
    so the count itself is cheap however large the expansion)."""
    size: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        children: list[yaml.Node] = []
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                children += [k, v]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        if done:
            total = 1 + sum(size.get(id(c), 0) for c in children)
            if total > MAX_NODES:
                raise InputFileError(
                    file,
                    f"refused: aliases expand to more than {MAX_NODES} nodes",
                    node.start_mark.line + 1,
                )
            size[id(node)] = total
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in size)


def compose(text: str, file: str) -> yaml.Node | None:
    """The document's node graph (None for an empty document), within the limits."""
    loader = _Loader(text, file)
    try:
        node = loader.get_single_node()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise InputFileError(file, f"not valid YAML: {problem}", line) from None
    finally:
        loader.dispose()
    if node is not None:
        _expanded_size(node, file)
    return node


def construct_scalar(node: yaml.ScalarNode) -> Any:
    """A scalar node's value as the safe loader reads it (int, float, bool, str, None,
    dates)."""
    return yaml.constructor.SafeConstructor().construct_object(node, deep=True)


def load(text: str, file: str) -> Any:
    """The document as plain Python values, within the limits; non-finite numbers
    (``.nan``, ``.inf``) are refused wherever they are."""
    node = compose(text, file)
    if node is None:
        return None
    return _plain(node, file, {})


def _plain(node: yaml.Node, file: str, memo: dict[int, Any]) -> Any:
    if id(node) in memo:
        return memo[id(node)]
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        memo[id(node)] = out
        for k, v in node.value:
            key = _plain(k, file, memo)
            try:
                hash(key)
            except TypeError:
                line = k.start_mark.line + 1
                raise InputFileError(file, "a mapping key must be a scalar", line) from None
            out[key] = _plain(v, file, memo)
        return out
    if isinstance(node, yaml.SequenceNode):
        seq: list[Any] = []
        memo[id(node)] = seq
        seq.extend(_plain(v, file, memo) for v in node.value)
        return seq
    assert isinstance(node, yaml.ScalarNode)
    try:
        value = construct_scalar(node)
    except yaml.YAMLError as exc:
        raise InputFileError(file, f"bad value: {exc}", node.start_mark.line + 1) from None
    if isinstance(value, float) and not math.isfinite(value):
        raise InputFileError(
            file, f"non-finite number {node.value!r} refused", node.start_mark.line + 1
        )
    memo[id(node)] = value
    return value
