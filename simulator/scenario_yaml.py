"""Reading a scenario file safely: a regular file of bounded size, YAML of bounded depth and
expanded size, no duplicate keys. Every failure is a ScenarioError naming the file."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import yaml

from simulator import scenario_limits as L
from simulator.scenario_model import ScenarioError

_MERGE = "tag:yaml.org,2002:merge"


class _TooDeep(yaml.YAMLError):
    def __init__(self, mark: yaml.Mark | None):
        self.mark = mark


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 2e6 / 1E-9 as floats (YAML 1.1 requires a dot), caps the
    nesting depth while composing (before any recursion can run deep) and rejects duplicate keys."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > L.MAX_YAML_DEPTH:
                raise _TooDeep(self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue  # unhashable: SafeConstructor reports it
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {short_repr(key)} (first on line {first + 1})", key_node.start_mark
                    )
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def cut(text: str, width: int = 200) -> str:
    """``text`` cut to ``width`` characters: what a file or a service wrote must not flood a message."""
    return text if len(text) <= width else text[: width - 3] + "..."


def short_repr(value, width: int = 60) -> str:
    """repr() cut to ``width`` characters (a huge int or string must not flood the message)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond Python's str-conversion digit limit
        return "<a very large integer>"
    return cut(text, width)


def _kind(mode: int) -> str | None:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return None if stat.S_ISREG(mode) else "not a regular file"


def read_text(p: Path) -> str:
    """The file's text, if it is a regular UTF-8 file of at most MAX_FILE_BYTES."""
    limit = L.MAX_FILE_BYTES
    try:
        st = p.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise ScenarioError(f"{p}: no such scenario file") from None
    except PermissionError:
        raise ScenarioError(f"{p}: cannot read the scenario file: permission denied") from None
    except (OSError, ValueError) as err:
        raise ScenarioError(f"{p}: cannot read the scenario file: {getattr(err, 'strerror', None) or err}") from None
    kind = _kind(st.st_mode)
    if kind is not None:
        raise ScenarioError(f"{p}: is {kind}, not a scenario file; give the path of a YAML file")
    if st.st_size > limit:
        raise ScenarioError(f"{p}: is {st.st_size:,} bytes; a scenario file is at most {limit:,} bytes")
    try:
        # O_NONBLOCK: a file swapped for a FIFO after the stat must not block the open.
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise ScenarioError(f"{p}: is not a regular file any more; give the path of a YAML file")
            raw = f.read(limit + 1)
    except PermissionError:
        raise ScenarioError(f"{p}: cannot read the scenario file: permission denied") from None
    except OSError as err:
        raise ScenarioError(f"{p}: cannot read the scenario file: {err.strerror or err}") from None
    if len(raw) > limit:
        raise ScenarioError(f"{p}: is over {limit:,} bytes; a scenario file is at most {limit:,} bytes")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a UTF-8 text file") from None


def _where(mark) -> str:
    return f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""


def parse_yaml(text: str, source: str) -> object:
    """The YAML document in ``text``; errors name ``source`` and the line, in one paragraph."""
    try:
        data = yaml.load(text, Loader=_Loader)
    except _TooDeep as err:
        raise ScenarioError(f"{source}: nested more than {L.MAX_YAML_DEPTH} levels deep{_where(err.mark)}; a scenario needs 5") from None
    except yaml.MarkedYAMLError as err:
        what = "; ".join(x for x in (err.context, err.problem) if x) or "syntax error"
        raise ScenarioError(f"{source}: not valid YAML: {what}{_where(err.problem_mark or err.context_mark)}") from None
    except yaml.YAMLError as err:
        raise ScenarioError(f"{source}: not valid YAML: {' '.join(str(err).split())}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deeply (at most {L.MAX_YAML_DEPTH} levels)") from None
    except ValueError as err:  # Python refuses to convert an integer of more than 4,300 digits
        what = "an integer has too many digits" if "digits" in str(err) else " ".join(str(err).split())
        raise ScenarioError(f"{source}: not valid YAML: {what}") from None
    check_size(data, source)
    return data


def check_size(data: object, source: str) -> None:
    """Refuse values that expand (through YAML aliases) beyond MAX_YAML_NODES or MAX_YAML_DEPTH.

    Aliases share one Python object, so a "billion laughs" file loads small, but validating it
    would visit every expanded value. The walk stops at the limit, so it is bounded itself.
    """
    count, stack = 0, [(data, 0)]
    while stack:
        value, depth = stack.pop()
        count += 1
        if count > L.MAX_YAML_NODES:
            raise ScenarioError(f"{source}: has more than {L.MAX_YAML_NODES:,} values once YAML aliases are expanded")
        if depth > L.MAX_YAML_DEPTH:
            raise ScenarioError(f"{source}: nested more than {L.MAX_YAML_DEPTH} levels deep (through YAML aliases)")
        if isinstance(value, dict):
            stack.extend((v, depth + 1) for kv in value.items() for v in kv)
        elif isinstance(value, (list, tuple, set)):
            stack.extend((v, depth + 1) for v in value)
