"""Configs: the one error they raise, small checks, and JSON for frozen dataclasses.

Every config is a frozen, keyword-only dataclass that checks itself in ``__post_init__``
and raises :class:`ConfigError` (a ``ValueError``) naming the field.  :func:`to_json` /
:func:`from_json` carry a config (nested dataclasses, tuples, dicts, optionals) to a child
process as a JSON file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A config field with a value it cannot have (the message names the field)."""


def did_you_mean(name: str, valid) -> str:
    """ " (did you mean 'x'?)" when ``name`` is close to one of ``valid``, else ""."""
    import difflib

    close = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check(ok: bool, cls: object, name: str, what: str, value: Any) -> None:
    """Raise ``ConfigError("Cls.name must be WHAT, got VALUE")`` unless ``ok``."""
    if not ok:
        owner = cls if isinstance(cls, str) else type(cls).__name__
        raise ConfigError(f"{owner}.{name} must be {what}, got {value!r}")


def positive(cfg: object, name: str, *, optional: bool = False) -> None:
    """``cfg.name`` is a finite number > 0 (or None when ``optional``)."""
    value = getattr(cfg, name)
    if optional and value is None:
        return
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    check(ok and math.isfinite(value) and value > 0, cfg, name, "a positive number", value)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def non_negative(cfg: object, name: str) -> None:
    """``cfg.name`` is a finite number ≥ 0."""
    value = getattr(cfg, name)
    check(_number(value) and value >= 0, cfg, name, "a number ≥ 0", value)


def within(cfg: object, name: str, lo: float, hi: float) -> None:
    """``cfg.name`` is a finite number in the closed interval [lo, hi]."""
    value = getattr(cfg, name)
    check(_number(value) and lo <= value <= hi, cfg, name, f"within [{lo}, {hi}]", value)


def finite(cfg: object, name: str) -> None:
    """``cfg.name`` is a finite number."""
    value = getattr(cfg, name)
    check(_number(value), cfg, name, "a finite number", value)


def non_negative_seq(cfg: object, name: str, length: int | None = None) -> None:
    """``cfg.name`` is a sequence of finite numbers ≥ 0 (of ``length`` values if given)."""
    value = getattr(cfg, name)
    ok = isinstance(value, tuple | list) and all(_number(v) and v >= 0 for v in value)
    ok = ok and (length is None or len(value) == length)
    what = "numbers ≥ 0" if length is None else f"{length} numbers ≥ 0"
    check(ok, cfg, name, what, value)


def positive_int(cfg: object, name: str) -> None:
    value = getattr(cfg, name)
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    check(ok, cfg, name, "an integer ≥ 1", value)


def freeze_tuple(cfg: object, *names: str) -> None:
    """Store list-valued fields as tuples (a frozen config holds no lists)."""
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, list):
            object.__setattr__(cfg, name, tuple(value))


# --- JSON ---


def to_dict(cfg: Any) -> Any:
    """A dataclass (recursively) as JSON-able values: tuples become lists, paths strings."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, list | tuple):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {str(k): to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    return cfg


def to_json(cfg: Any) -> str:
    return json.dumps(to_dict(cfg), indent=1, sort_keys=True)


#: What a scalar field must hold, for :func:`from_dict`'s message.
_SCALARS: dict[type, str] = {
    bool: "true or false",
    int: "an integer",
    float: "a number",
    str: "text",
}


class _WrongType(TypeError):
    """A value that does not fit its field's type (``what`` the field needs)."""

    def __init__(self, what: str) -> None:
        super().__init__(what)
        self.what = what


def _build(tp: Any, value: Any) -> Any:
    if value is None:
        return None
    origin = typing.get_origin(tp)
    if tp in _SCALARS:
        ok = isinstance(value, int | float) if tp is float else isinstance(value, tp)
        if not ok or (tp is not bool and isinstance(value, bool)):
            raise _WrongType(_SCALARS[tp])
    if origin is dict and not isinstance(value, dict):
        raise _WrongType("an object")
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        return _build(options[0], value) if len(options) == 1 else value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value)
    if (origin is tuple or tp is tuple) and not isinstance(value, list | tuple):
        raise _WrongType("a list")
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v) for v in value)
        if len(args) != len(value):
            raise _WrongType(f"a list of {len(args)}")
        return tuple(_build(a, v) for a, v in zip(args, value, strict=True))
    if tp is tuple:
        return tuple(value)
    if tp is Path:
        return Path(value)
    if tp is float and isinstance(value, int):
        return float(value)
    return value


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """The dataclass ``cls`` from :func:`to_dict`'s output (unknown keys, missing required
    ones and values of the wrong type refused: a :class:`ConfigError` naming the field)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__} must be an object, got {data!r:.40}")
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - {f.name for f in fields})
    if unknown:
        raise ConfigError(f"{cls.__name__} has no field {unknown[0]!r}")
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in data:
            raise ConfigError(f"{cls.__name__}.{f.name} is missing")
    values = {}
    for k, v in data.items():
        try:
            values[k] = _build(hints[k], v)
        except _WrongType as exc:
            raise ConfigError(f"{cls.__name__}.{k} must be {exc.what}, got {v!r:.40}") from None
    return cls(**values)


def from_json(cls: type[T], text: str) -> T:
    return from_dict(cls, json.loads(text))


def write_json(cfg: Any, path: Path) -> Path:
    path = Path(path)
    path.write_text(to_json(cfg))
    return path


def read_json(cls: type[T], path: Path) -> T:
    return from_json(cls, Path(path).read_text())
