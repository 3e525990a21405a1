"""The one YAML reader of homdisc (specs for every command and for ``batch``).

:func:`read_yaml` reads a file, :func:`parse_yaml` a string. Both parse once (PyYAML's
safe loader: no Python tags ever run), then check the composed node tree once before
building Python objects:

- only regular files are read (a FIFO, ``/dev/zero``, a directory are refused before
  opening), and at most :data:`MAX_FILE_BYTES`;
- nesting depth at most :data:`MAX_DEPTH` (flow brackets are counted in the text before
  parsing, whose cost grows with the square of that depth; aliases included after);
- at most :data:`MAX_VALUES` values once aliases are expanded (an "alias bomb" of a few
  hundred bytes that expands to billions of values is refused in milliseconds: every
  node is visited once, aliased nodes are not walked again);
- at most :data:`MAX_LIST` items in one list;
- duplicate mapping keys are errors (YAML says keys are unique; PyYAML keeps the last);
- YAML 1.1 number forms are refused: sexagesimal ``1:30`` (= 90), hexadecimal ``0x10``,
  octal ``017``, binary ``0b1``, digit separators ``1_000``. PyYAML reads
  them as numbers, YAML 1.2 and most other tools do not; a spec that means 90 should
  say 90 (quote the text to get a string). Exponent floats without a dot (``1e-9``)
  are read as numbers, as YAML 1.2 does.

Every problem is a :class:`~homdisc_cli.errors.SpecError` with one line
``<file>: <reason>`` (with the line number where there is one).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from ..errors import SpecError

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_LIST",
    "MAX_VALUES",
    "SpecLoader",
    "parse_yaml",
    "read_text",
    "read_yaml",
    "yaml_error_message",
]

#: largest spec file read (bytes); ``--allow-large`` multiplies the size limits by
#: :data:`LARGE_FACTOR`
MAX_FILE_BYTES = 2**20
#: deepest nesting of lists / mappings (a spec needs 3: ``design.blocks_override[i].X``)
MAX_DEPTH = 40
#: values (scalars + collections) after expanding aliases
MAX_VALUES = 200_000
#: items in one list (or entries in one mapping)
MAX_LIST = 10_000
LARGE_FACTOR = 16

_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"
_YAML11_NUMBER = re.compile(
    r"""^[-+]?(?:
        0[xX][0-9a-fA-F_]+ | 0[0-7_]+ | 0[bB][01_]+     # hex, octal, binary
      | [0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?        # sexagesimal 1:30, 1:30.5
      | [^:]*_[^:]*                                        # digit separators 1_000
    )$""",
    re.VERBOSE,
)


class SpecLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that reads exponent floats without a dot (``1e-9``) as numbers
    (YAML 1.2). Nothing else changes: still safe (no Python tags)."""


_FAST = getattr(yaml, "CSafeLoader", None)


def _loader_class() -> type:
    """libyaml's C parser (much faster on large files) with our resolver when available."""
    if _FAST is None:
        return SpecLoader

    class _CSpecLoader(_FAST):  # type: ignore[misc, valid-type]
        pass

    _CSpecLoader.yaml_implicit_resolvers = SpecLoader.yaml_implicit_resolvers
    return _CSpecLoader


SpecLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)
_LOADER = _loader_class()


def yaml_error_message(err: yaml.YAMLError, source: str) -> str:
    """One line ``<source>: invalid YAML at line L, column C: <problem>``.

    Parameters
    ----------
    err : yaml.YAMLError
        The parser's error.
    source : str
        The file name.
    """
    mark = getattr(err, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = getattr(err, "problem", None) or str(err)
    if isinstance(err, yaml.constructor.ConstructorError) and "tag" in str(problem):
        problem = f"unsupported YAML tag ({problem}); only plain YAML data is allowed"
    return " ".join(f"{source}: invalid YAML{where}: {problem}".split())


def _check_tree(root: yaml.Node, source: str, max_values: int, max_list: int) -> None:
    """Duplicate keys, YAML 1.1 numbers, list lengths (each node once) and the expanded
    size (memoised per node, so aliases cost nothing)."""
    size: dict[int, int] = {}
    order: list[yaml.Node] = []  # post-order, iteratively (no recursion)
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    seen: set[int] = set()
    while stack:
        node, done = stack.pop()
        if done:
            order.append(node)
            continue
        if id(node) in seen:
            continue
        seen.add(id(node))
        stack.append((node, True))
        line = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            if len(node.value) > max_list:
                raise SpecError(f"{source}: line {line}: mapping with more than {max_list} "
                                "entries")
            keys: set[Any] = set()
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode):
                    if k.value in keys and k.value != "<<":
                        raise SpecError(f"{source}: duplicate key '{k.value}' at line "
                                        f"{k.start_mark.line + 1}")
                    keys.add(k.value)
                stack.append((k, False))
                stack.append((v, False))
        elif isinstance(node, yaml.SequenceNode):
            if len(node.value) > max_list:
                raise SpecError(f"{source}: line {line}: list with more than {max_list} items")
            stack.extend((v, False) for v in node.value)
        elif (isinstance(node, yaml.ScalarNode) and not node.style
              and node.tag in (_INT_TAG, _FLOAT_TAG) and _YAML11_NUMBER.match(node.value)):
            raise SpecError(
                f"{source}: line {line}: '{node.value}' is a YAML 1.1 number form "
                "(sexagesimal 1:30, hexadecimal 0x.., octal 0.., binary 0b.. or digit "
                "separators 1_000), which homdisc does not read; write the plain decimal "
                "number (or quote it for text)"
            )
    depth: dict[int, int] = {}
    for node in order:
        if isinstance(node, yaml.MappingNode):
            s = 1 + sum(size[id(k)] + size[id(v)] for k, v in node.value)
            d = 1 + max((depth[id(v)] for _, v in node.value), default=0)
        elif isinstance(node, yaml.SequenceNode):
            s = 1 + sum(size[id(v)] for v in node.value)
            d = 1 + max((depth[id(v)] for v in node.value), default=0)
        else:
            s, d = 1, 0
        if d > MAX_DEPTH:
            raise SpecError(f"{source}: line {node.start_mark.line + 1}: nested deeper than "
                            f"{MAX_DEPTH} levels")
        depth[id(node)] = d
        if s > max_values:
            raise SpecError(
                f"{source}: line {node.start_mark.line + 1}: expands to more than "
                f"{max_values} values (aliases included); a spec this large is refused"
            )
        size[id(node)] = s


_STRIP = re.compile(r"'(?:[^']|'')*'|\"(?:[^\"\\]|\\.)*\"|(?:^|(?<=\s))#[^\n]*")
_BRACKET = re.compile(r"[\[\]{}]")


def _flow_depth_exceeds(text: str, limit: int) -> int | None:
    """Line of the first ``[``/``{`` nested deeper than ``limit`` (quotes and comments
    skipped), or None. PyYAML's scanner is quadratic in the flow nesting depth, so this
    runs before it."""
    if text.count("[") + text.count("{") <= limit:
        return None
    stripped = _STRIP.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    depth = 0
    for m in _BRACKET.finditer(stripped):
        depth += 1 if m.group() in "[{" else -1
        if depth > limit:
            return stripped.count("\n", 0, m.start()) + 1
        depth = max(depth, 0)
    return None


def parse_yaml(text: str, source: str = "<spec>", allow_large: bool = False) -> Any:
    """Parse YAML ``text`` once with the checks of this module; returns plain data.

    Parameters
    ----------
    text : str
        The YAML text.
    source : str, optional
        The name messages use for the input (default: the path).
    allow_large : bool, optional
        Lift the size limits.
    """
    f = LARGE_FACTOR if allow_large else 1
    if len(text) > MAX_FILE_BYTES * f:
        raise SpecError(f"{source}: larger than {MAX_FILE_BYTES * f} bytes; refused")
    deep = _flow_depth_exceeds(text, MAX_DEPTH)
    if deep is not None:
        raise SpecError(f"{source}: line {deep}: nested deeper than {MAX_DEPTH} levels")
    loader = _LOADER(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise SpecError(f"{source}: nested deeper than {MAX_DEPTH} levels") from None
        if node is None:
            return None
        _check_tree(node, source, MAX_VALUES * f, MAX_LIST * f)
        try:
            return loader.construct_document(node)
        except (ValueError, TypeError, OverflowError) as e:
            # an explicit tag on a value it cannot build (``!!float '0x10'``, ``!!int x``)
            raise SpecError(" ".join(f"{source}: a tagged value cannot be read ({e})"
                                     .split())) from None
    except yaml.YAMLError as e:
        raise SpecError(yaml_error_message(e, source)) from None
    finally:
        loader.dispose()


def read_text(path: str | Path, source: str | None = None, allow_large: bool = False,
              expected: str = "a YAML spec file") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_FILE_BYTES` bytes
    (``expected`` names the file in the messages).

    Parameters
    ----------
    path : str or Path
        The file.
    source : str, optional
        The name messages use for the input (default: the path).
    allow_large : bool, optional
        Lift the size limits.
    expected : str, optional
        What the file should be, for messages.
    """
    source = str(path) if source is None else source
    limit = MAX_FILE_BYTES * (LARGE_FACTOR if allow_large else 1)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise SpecError(f"{source}: no such file") from None
    except OSError as e:
        raise SpecError(" ".join(f"{source}: cannot read: {e.strerror or e}".split())) from None
    if stat.S_ISDIR(st.st_mode):
        raise SpecError(f"{source}: is a directory, expected {expected}")
    if not stat.S_ISREG(st.st_mode):
        raise SpecError(f"{source}: not a regular file (a pipe, device or socket); "
                        f"give {expected}")
    if st.st_size > limit:
        raise SpecError(f"{source}: {st.st_size} bytes, larger than the {limit}-byte limit "
                        f"of {expected}" + ("" if allow_large else " (--allow-large raises it)"))
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):  # swapped after the stat
                raise SpecError(f"{source}: not a regular file")
            with os.fdopen(fd, "rb", closefd=False) as fh:
                data = fh.read(limit + 1)
        finally:
            os.close(fd)
    except OSError as e:
        raise SpecError(" ".join(f"{source}: cannot read: {e.strerror or e}".split())) from None
    if len(data) > limit:
        raise SpecError(f"{source}: larger than the {limit}-byte limit of {expected}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{source}: not a UTF-8 text file") from None


def read_yaml(path: str | Path, source: str | None = None, allow_large: bool = False) -> Any:
    """Read and parse a YAML file (see the module docstring for the limits).

    Parameters
    ----------
    path : str or Path
        The file.
    source : str, optional
        The name messages use for the input (default: the path).
    allow_large : bool, optional
        Lift the size limits.
    """
    source = str(path) if source is None else source
    return parse_yaml(read_text(path, source, allow_large), source, allow_large)
