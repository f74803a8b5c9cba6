"""Config dataclasses as plain dicts, for checkpoints and ``config.json``.

Every component keeps its settings in one frozen dataclass whose fields carry attribute
docstrings. tyro makes the command line of the same fields (``hidden_dims`` → ``--hidden-dims``,
the docstring and the default as help; see ``piano_policy.train``), and :func:`to_dict` the
dict stored with a run, so the CLI, the saved config and the code cannot disagree.
"""

import dataclasses
import typing
from typing import Any


class ConfigError(ValueError):
    """Raised when a configuration value is invalid or a config dict does not fit its class."""


def to_dict(config) -> dict[str, Any]:
    """The config as a JSON- and checkpoint-safe dict (tuples become lists)."""
    return _plain(dataclasses.asdict(config))


def from_dict(cls: type, values: dict[str, Any]):
    """The inverse of :func:`to_dict`.

    Raises:
        ConfigError: a key is not a field of ``cls`` or a value is invalid.
    """
    if not isinstance(values, dict):
        raise ConfigError(f"a {cls.__name__} must be a dict, got {type(values).__name__}")
    hints = typing.get_type_hints(cls)
    names = {field.name for field in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} fields: {', '.join(unknown)}")
    kwargs = {}
    for name, value in values.items():
        kind = hints[name]
        kwargs[name] = (
            from_dict(kind, value) if dataclasses.is_dataclass(kind) else _coerce(value, kind)
        )
    try:
        return cls(**kwargs)
    except TypeError as error:
        raise ConfigError(f"invalid {cls.__name__}: {error}") from None


def _coerce(value, kind):
    if typing.get_origin(kind) is tuple:
        return tuple(value)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
