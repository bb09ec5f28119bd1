"""TOML files of the study (scenarios, campaigns), read with one-line errors.

:func:`read_toml_file` reads a file (a missing, unreadable, non-UTF-8 or
invalid one is one :class:`ScenarioError`); :class:`Reader` gives typed
access to its tables, each mistake one :class:`ScenarioError` naming the
file, the key (``criteria[2].after``) and the reason; :meth:`Reader.finish`
refuses the keys nobody read.  :mod:`study.scenario`, :mod:`campaigns`
and :mod:`campaigns.sensitivity` read their files with it.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Optional

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class ScenarioError(ValueError):
    """A mistake in a scenario file: names the file, the key and the reason."""

    def __init__(self, path, key: str, reason: str):
        self.path, self.key, self.reason = Path(path) if path else None, key, reason
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{key}: {reason}" if key else f"{where}{reason}")


class Reader:
    """Typed access to a TOML table, with errors that name the file and key."""

    def __init__(self, path: Path, table: dict, prefix: str = ""):
        self.path, self.table, self.prefix = path, table, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def error(self, name: str, reason: str) -> ScenarioError:
        return ScenarioError(self.path, self.key(name), reason)

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name, required=False):
        """The value of key ``name`` as TOML gave it (None if absent), marked as read."""
        self.used.add(name)
        if name not in self.table:
            if required:
                raise self.error(name, "missing (required)")
            return None
        return self.table[name]

    def string(self, name, required=True, default=None, choices=None) -> Optional[str]:
        value = self.raw(name, required)
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {type_name(value)} {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"{value!r} is not one of {', '.join(map(repr, choices))}")
        return value

    def number(self, name, required=True, default=None, unit="", positive=False,
               non_negative=False) -> Optional[float]:
        value = self.raw(name, required)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected a number{f' [{unit}]' if unit else ''}, "
                                   f"got {type_name(value)} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"{value!r} is not a finite number")
        if positive and value <= 0:
            raise self.error(name, f"{value!r}{f' {unit}' if unit else ''} must be positive")
        if non_negative and value < 0:
            raise self.error(name, f"{value!r}{f' {unit}' if unit else ''} must not be negative")
        return value

    def sub(self, name, required=False) -> Optional["Reader"]:
        value = self.raw(name, required)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {type_name(value)} {value!r}")
        return Reader(self.path, value, f"{self.key(name)}.")

    def list_of(self, name, kind, required=False) -> list:
        value = self.raw(name, required)
        if value is None:
            return []
        if not isinstance(value, list) or not all(isinstance(v, kind) for v in value):
            raise self.error(name, f"expected a list of {kind.__name__}"
                                   + ("s" if kind is not dict else " tables")
                                   + f", got {value!r}")
        return value

    def finish(self, allowed: Optional[set] = None) -> None:
        """Refuse every key that was not read (or not in ``allowed``)."""
        allowed = self.used if allowed is None else allowed
        unknown = [k for k in self.table if k not in allowed]
        if unknown:
            raise self.error(unknown[0], "unknown key (expected one of: "
                             + ", ".join(sorted(allowed)) + ")")


def type_name(value) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def read_toml_file(path: Path, kind: str, known) -> tuple[str, dict]:
    """(text, TOML table) of a scenario or campaign file.

    A missing, unreadable, non-UTF-8 or invalid file, or a folder, is refused
    with one :class:`ScenarioError`; a missing one lists the known files
    (``known()``: their paths) of that ``kind``.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        names = ", ".join(p.stem for p in known()) or "none"
        raise ScenarioError(path, "", f"no such {kind} file ({kind}s: {names})") from None
    except IsADirectoryError:
        raise ScenarioError(path, "", f"is a folder, not a {kind} file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte {exc.start}: "
                                      f"{exc.object[exc.start:exc.start + 1]!r}); TOML files "
                                      "are UTF-8") from None
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot be read: {exc.strerror or exc}") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML: {exc}") from None


def read_name_and_description(r: "Reader") -> tuple[str, str]:
    """``name`` (it names the results folder, so it must equal the file name) and
    ``description`` of a scenario or campaign file."""
    name = r.string("name")
    if not _NAME.match(name):
        raise r.error("name", f"{name!r}: use letters, digits, '_', '-', '.' (it names the "
                              "results folder)")
    if name != r.path.stem:
        raise r.error("name", f"{name!r} must equal the file name {r.path.stem!r}")
    return name, r.string("description")
