"""Reading a settings file as YAML, strictly: what silence would hide is an error.

A key written twice in one mapping is an error (plain PyYAML keeps the last); ``1e7`` is a number
as in YAML 1.2 (YAML 1.1 reads an exponent without a dot or sign as text); the file must be a
readable, regular, UTF-8 file of at most :data:`MAX_SETTINGS_BYTES`. Every failure is one line
naming the file and, where it has one, the line. Scenario files and estimator configurations are
read through :func:`read_settings`.
"""

from __future__ import annotations

import pathlib
import re
import stat
import typing

import yaml

# A settings file is a page of settings; anything far larger is a wrong path (a log, a device).
MAX_SETTINGS_BYTES = 1 << 20


class StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader with duplicate keys refused and YAML 1.2 exponents read as numbers."""

    def construct_mapping(self, node, deep=False):
        first_lines = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # '<<: *defaults' may be overridden by the keys written beside it
            key = self.construct_object(key_node, deep=True)
            try:
                first = first_lines.get(key)
            except TypeError:
                continue  # an unhashable key: SafeLoader's own check reports it
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first at line {first})", key_node.start_mark
                )
            first_lines[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep)


StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"),
)


def yaml_problem(error: yaml.YAMLError) -> str:
    """A YAML error on one line: where (line, column) and what, without PyYAML's source excerpt."""
    mark = getattr(error, "problem_mark", None)
    problem = getattr(error, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(error).split())
    context = getattr(error, "context", None)
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}{f' ({context})' if context else ''}"


def read_settings(
    path: pathlib.Path, what: str, error: type[Exception], loader: type[yaml.SafeLoader] = StrictLoader
) -> typing.Any:
    """The YAML document of a settings file; ``error`` naming ``what`` and the file for anything that is
    not a readable, regular, UTF-8 file holding one valid YAML document. ``loader``: a StrictLoader."""
    where = f"{what} {str(path)!r}"
    try:
        info = path.stat()
        if stat.S_ISDIR(info.st_mode):
            raise error(f"{where}: is a directory; expected a YAML file")
        if not stat.S_ISREG(info.st_mode):  # a pipe or device could block or never end
            raise error(f"{where}: not a regular file")
        if info.st_size > MAX_SETTINGS_BYTES:
            raise error(f"{where}: {info.st_size} bytes; a settings file has at most {MAX_SETTINGS_BYTES}")
        data = path.read_bytes()
    except OSError as os_error:
        raise error(f"{where}: {os_error.strerror or os_error}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as decode_error:
        line = data.count(b"\n", 0, decode_error.start) + 1
        raise error(
            f"{where}: not UTF-8 text: byte 0x{data[decode_error.start]:02x} at byte offset {decode_error.start} (line {line})"
        ) from None
    try:
        return yaml.load(text, Loader=loader)
    except yaml.YAMLError as yaml_error:
        raise error(f"{where}: not valid YAML: {yaml_problem(yaml_error)}") from None
