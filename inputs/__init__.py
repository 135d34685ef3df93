"""Untrusted input, checked at the door: YAML files with size, depth and alias limits,
and command-line values with their ranges. A leaf package: ``sim`` and ``bridge`` both
use it, and it imports neither."""

from inputs.args import finite, port, positive, sysid, whole
from inputs.yaml_file import (
    MAX_ALIASES,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_NODES,
    InputFileError,
    compose,
    construct_scalar,
    load,
    read_text,
)

__all__ = [
    "MAX_ALIASES",
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "InputFileError",
    "compose",
    "construct_scalar",
    "finite",
    "load",
    "port",
    "positive",
    "read_text",
    "sysid",
    "whole",
]
