"""Typed configuration from TOML: unknown keys, wrong types and bad values name the key.

A config schema is a (nested) frozen dataclass. :func:`from_dict` builds it from a plain dict
(e.g. parsed TOML), checking every key against the dataclass fields and every value against
the field's type annotation (``int``, ``float``, ``str``, ``bool``, ``list[...]``,
``tuple[...]``, ``dict[str, ...]``, ``Literal[...]``, ``X | None`` and nested dataclasses).
A schema's own ``ValueError`` from ``__post_init__`` is re-raised as :class:`ConfigError`
with the table's name -- and the key's, when one value alone causes it. Range checks live in
each schema's ``__post_init__`` and raise :class:`ConfigError` naming the key; the helpers
:func:`check_fields` (the same type check for a dataclass built in code) and
:func:`check_number` (finite, integer, bounds) do it in one line each.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, cast, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration key is unknown, has the wrong type or an impossible value."""


def _typed(value: Any, tp: Any, key: str, parse: bool) -> Any:
    """``value`` checked against the type annotation ``tp``; the one type check behind
    :func:`from_dict` and :func:`check_value`.

    ``parse=True``: data parsed from TOML / JSON, returned converted (a table becomes its
    dataclass, a list a tuple where ``tp`` says tuple, an integer a float where ``tp`` says
    float); only Python's own scalar types pass. ``parse=False``: an object made in code,
    returned as it is; NumPy scalars pass, a nested dataclass must be an instance of it.
    In both, ``int`` rejects booleans and ``float`` accepts integers.
    """
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _typed_dataclass(value, tp, key, parse)
    if origin in (typing.Union, types.UnionType):
        return _typed_union(value, tp, key, parse)
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{key}: must be one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin is dict or tp is dict:
        return _typed_dict(value, tp, key, parse)
    if origin in (list, tuple) or tp in (list, tuple):
        return _typed_sequence(value, tp, key, parse)
    for scalar, check in _SCALAR_CHECKS:  # by identity: any annotation, hashable or not
        if tp is scalar:
            return check(value, key, parse)
    raise TypeError(f"unsupported config type {tp!r} for {key}")


def _typed_dataclass(value: Any, tp: type, key: str, parse: bool) -> Any:
    """A nested schema: parsed data is a table built into ``tp``; in code, an instance."""
    if not parse:
        if not isinstance(value, tp):
            raise ConfigError(f"{key}: expected a {tp.__name__}, got {_describe(value)}")
        return value
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
    return from_dict(tp, value, prefix=key)


def _typed_union(value: Any, tp: Any, key: str, parse: bool) -> Any:
    """``X | Y | None``: the first option that accepts ``value``; else the first option's
    message."""
    errors = []
    for option in get_args(tp):
        if option is type(None):
            if value is None:
                return None
            continue
        try:
            return _typed(value, option, key, parse)
        except ConfigError as exc:
            errors.append(str(exc))
    raise ConfigError(errors[0] if errors else f"{key}: unexpected value {value!r}")


def _typed_dict(value: Any, tp: Any, key: str, parse: bool) -> Any:
    """``dict[str, X]``: string keys, every value an ``X`` (keys named ``key.k``)."""
    if not isinstance(value, dict):
        got = type(value).__name__ if parse else _describe(value)
        raise ConfigError(f"{key}: expected a table, got {got}")
    args = get_args(tp)
    item = args[1] if len(args) == 2 else Any
    out = {}
    for k, v in value.items():
        if not isinstance(k, str):
            raise ConfigError(f"{key}: keys must be strings, got {k!r}")
        out[k] = _typed(v, item, f"{key}.{k}", parse)
    return out if parse else value


def _typed_sequence(value: Any, tp: Any, key: str, parse: bool) -> Any:
    """``list[X]``, ``tuple[X, ...]`` or fixed ``tuple[X, Y]`` (items named ``key[i]``);
    parsed data becomes a tuple where ``tp`` says tuple."""
    origin = get_origin(tp)
    if not isinstance(value, list | tuple):
        got = type(value).__name__ if parse else _describe(value)
        raise ConfigError(f"{key}: expected a list, got {got}")
    args = get_args(tp)
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        items = [_typed(v, a, f"{key}[{i}]", parse)
                 for i, (v, a) in enumerate(zip(value, args, strict=True))]
    else:
        item = args[0] if args else Any
        items = [_typed(v, item, f"{key}[{i}]", parse) for i, v in enumerate(value)]
    if not parse:
        return value
    return tuple(items) if (origin is tuple or tp is tuple) else items


# scalars: parsed data holds Python's own types; objects made in code may hold NumPy's
def _bools(parse: bool) -> tuple[type, ...]:
    return (bool,) if parse else (bool, _np_bool())


def _typed_bool(value: Any, key: str, parse: bool) -> Any:
    if not isinstance(value, _bools(parse)):
        raise ConfigError(f"{key}: expected true/false, got {_describe(value)}")
    return value


def _typed_int(value: Any, key: str, parse: bool) -> Any:
    import numbers

    integral: Any = int if parse else numbers.Integral
    if isinstance(value, _bools(parse)) or not isinstance(value, integral):
        raise ConfigError(f"{key}: expected an integer, got {_describe(value)}")
    return value


def _typed_float(value: Any, key: str, parse: bool) -> Any:
    import math
    import numbers

    real: Any = int | float if parse else numbers.Real
    if isinstance(value, _bools(parse)) or not isinstance(value, real):
        raise ConfigError(f"{key}: expected a number, got {_describe(value)}")
    if parse and not math.isfinite(value):  # TOML's nan and inf
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    return float(value) if parse else value


def _typed_str(value: Any, key: str, parse: bool) -> Any:
    if not isinstance(value, str):
        raise ConfigError(f"{key}: expected a string, got {_describe(value)}")
    return value


_SCALAR_CHECKS: tuple[tuple[type, typing.Callable[[Any, str, bool], Any]], ...] = (
    (bool, _typed_bool), (int, _typed_int), (float, _typed_float), (str, _typed_str),
)


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; every problem names its dotted key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a table")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f" in [{prefix}]" if prefix else ""
        raise ConfigError(f"unknown key(s) {unknown}{where}; known: {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _typed(value, hints[name], key, parse=True)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        culprits = _culprits(cls, kwargs)
        where = ", ".join(f"{prefix}.{c}" if prefix else c for c in culprits)
        raise ConfigError(f"{where or prefix or 'config'}: {exc}") from None


def _culprits(cls: type, kwargs: dict[str, Any]) -> list[str]:
    """The keys whose value alone (the other fields at their defaults) makes ``cls`` raise:
    for a schema whose own check does not name the key. Empty if no single key does (a bad
    combination) or ``cls`` has fields without defaults."""
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if any(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
           for f in fields):
        return []
    out = []
    for name, value in kwargs.items():
        try:
            cls(**{name: value})
        except (TypeError, ValueError):
            out.append(name)
        except Exception:  # noqa: BLE001 - only a hint for the message
            pass
    return out


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_value(value: Any, tp: Any, key: str) -> None:
    """Check an already-built value against a type annotation (no conversion): what
    :func:`from_dict` checks for parsed data, for objects made in code. ``int`` rejects
    booleans, ``float`` accepts integers, a nested dataclass must be an instance of it."""
    _typed(value, tp, key, parse=False)


def parse_value(value: Any, tp: Any, key: str) -> Any:
    """One value of parsed data (TOML / JSON) checked against the type annotation ``tp`` and
    returned converted, as :func:`from_dict` does for each field: lists become tuples where
    ``tp`` says tuple, integers floats where it says float; NaN and inf are refused."""
    return _typed(value, tp, key, parse=True)


def _np_bool() -> type:
    try:
        import numpy as np

        return np.bool_  # type: ignore[no-any-return]
    except ImportError:  # pragma: no cover
        return bool


def check_table(d: Any, cls: type, what: str) -> dict[str, Any]:
    """``d`` is a table (dict) whose keys are all fields of dataclass ``cls``; else a
    :class:`ConfigError` naming ``what``, the unknown keys and the known ones. Returns a
    copy of ``d``."""
    if not isinstance(d, dict):
        raise ConfigError(f"{what}: expected a table, got {type(d).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"unknown {what} key(s) {unknown}; known: {sorted(known)}")
    return dict(d)


def check_fields(obj: Any, prefix: str = "") -> None:
    """:func:`check_value` for every field of dataclass instance ``obj`` (keys named
    ``prefix.field``)."""
    hints = get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f"{prefix}.{f.name}" if prefix else f.name
        check_value(getattr(obj, f.name), hints[f.name], key)


def check_number(key: str, value: Any, lo: float | None = None, hi: float | None = None, *,
                 integer: bool = False, lo_open: bool = False, hi_open: bool = False) -> None:
    """``value`` is a finite number (an integer if ``integer``) in [lo, hi] (open ends as
    asked); else :class:`ConfigError` naming ``key``."""
    import math
    import numbers

    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral if integer
                                                 else numbers.Real):
        raise ConfigError(f"{key}: expected {kind}, got {_describe(value)}")
    if not integer and not math.isfinite(float(value)):
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    # typeshed's numbers.Real declares only < and <=; the reals accepted here (int, float,
    # NumPy scalars) compare with a float both ways
    num = cast(float, value)
    low = lo is not None and (num <= lo if lo_open else num < lo)
    high = hi is not None and (num >= hi if hi_open else num > hi)
    if low or high:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        rng = f"{left}{'-inf' if lo is None else _g(lo)}, {'inf' if hi is None else _g(hi)}{right}"
        raise ConfigError(f"{key}: must lie in {rng}, got {_describe(value)}")


def _g(x: float) -> str:
    return f"{x:_}" if isinstance(x, int) and abs(x) >= 10_000 else f"{x:g}"


def to_dict(obj: Any) -> Any:
    """Dataclass -> plain dict/list structure (tuples become lists, dicts recursed), for
    TOML/JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):  # tables of dataclasses (model_free.algos)
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` on top of ``base``, recursively for tables."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; a missing, unreadable, non-UTF-8 or invalid file is a
    :class:`ConfigError` naming it."""
    from ionocraft.runtime.files import CorruptFile
    from ionocraft.runtime.readers import read_text

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such configuration file")
    try:
        text = read_text(path, "TOML file")
    except CorruptFile as exc:
        raise ConfigError(str(exc)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_strip_none(v) for v in obj]
    return obj


def dumps_toml(data: dict[str, Any]) -> str:
    """TOML text of a plain config dict (keys whose value is None are left out)."""
    import tomli_w

    return tomli_w.dumps(_strip_none(data))
