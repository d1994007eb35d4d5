"""The one error type for a configuration file that cannot be used.

Every message names the file, the field (as a dotted path such as
``thrusters[2].direction``) and what was expected, so a user can fix the file
without reading the loader's code.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence


class ConfigError(ValueError):
    """A configuration file is malformed: names file, field and expectation."""

    def __init__(self, source: str | Path, field: str, expected: str, got: Any = None):
        self.source = str(source)
        self.field = field
        self.expected = expected
        self.got = got
        got_text = "" if got is None else f" (got {got!r})"
        super().__init__(f"{self.source}: field '{field}': expected {expected}{got_text}")


class FieldReader:
    """Reads typed fields out of a YAML mapping, raising ConfigError on misuse.

    Keeps the loaders declarative: ``r.positive("mass_kg")`` instead of
    hand-written isinstance checks at every field.
    """

    def __init__(self, source: str | Path, data: Any, prefix: str = ""):
        self.source = source
        self.prefix = prefix
        if not isinstance(data, Mapping):
            raise ConfigError(source, prefix or "<top level>", "a mapping of field: value", type(data).__name__)
        self.data = data

    def path(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                raise ConfigError(self.source, self.path(key), "this field to be present (it is missing)")
            return default
        return self.data[key]

    def child(self, key: str, default: Any = ...) -> "FieldReader":
        return FieldReader(self.source, self.raw(key, default), self.path(key))

    def string(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise ConfigError(self.source, self.path(key), "a string", value)
        return value

    def choice(self, key: str, options: Sequence[str], default: Any = ...) -> str:
        value = self.string(key, default)
        if value not in options:
            raise ConfigError(self.source, self.path(key), f"one of {list(options)}", value)
        return value

    def number(self, key: str, default: Any = ..., *, minimum: float | None = None,
               maximum: float | None = None, positive: bool = False) -> float:
        value = self.raw(key, default)
        return check_number(self.source, self.path(key), value, minimum=minimum,
                            maximum=maximum, positive=positive)

    def positive(self, key: str, default: Any = ...) -> float:
        return self.number(key, default, positive=True)

    def integer(self, key: str, default: Any = ..., *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(self.source, self.path(key), "an integer", value)
        if minimum is not None and value < minimum or maximum is not None and value > maximum:
            raise ConfigError(self.source, self.path(key), f"an integer in [{minimum}, {maximum}]", value)
        return value

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise ConfigError(self.source, self.path(key), "true or false", value)
        return value

    def vector(self, key: str, length: int, default: Any = ...) -> tuple[float, ...]:
        value = self.raw(key, default)
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise ConfigError(self.source, self.path(key), f"a list of {length} numbers", value)
        return tuple(check_number(self.source, f"{self.path(key)}[{i}]", v) for i, v in enumerate(value))

    def list_of_mappings(self, key: str) -> list["FieldReader"]:
        value = self.raw(key)
        if not isinstance(value, list) or not value:
            raise ConfigError(self.source, self.path(key), "a non-empty list of mappings", value)
        return [FieldReader(self.source, item, f"{self.path(key)}[{i}]") for i, item in enumerate(value)]

    def reject_unknown(self, known: Sequence[str]) -> None:
        """Refuse misspelt keys: a silently ignored typo is a wrong vehicle."""
        unknown = sorted(set(self.data) - set(known))
        if unknown:
            raise ConfigError(self.source, self.path(str(unknown[0])),
                              f"one of the known fields {sorted(known)}", "unknown field")


def check_number(source: str | Path, field: str, value: Any, *, minimum: float | None = None,
                 maximum: float | None = None, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, "a number", value)
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(source, field, "a finite number (not NaN or infinity)", value)
    if positive and number <= 0.0:
        raise ConfigError(source, field, "a positive number", value)
    if minimum is not None and number < minimum:
        raise ConfigError(source, field, f"a number >= {minimum}", value)
    if maximum is not None and number > maximum:
        raise ConfigError(source, field, f"a number <= {maximum}", value)
    return number


def load_yaml_mapping(path: str | Path) -> Any:
    """Parse a YAML file, turning syntax errors into ConfigError naming the file."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(path, "<file>", "a readable YAML file", str(exc)) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(path, "<file>", "valid YAML", str(exc).replace("\n", " ")) from exc
