"""Configs: dataclass defaults, then an optional YAML file, then `--set a.b=c` overrides.

Every value is checked against its dataclass field type when it is merged, so a typo or a wrong
type is a one-line UserError naming the full dotted key, not a crash deep inside a pipeline.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, Union

import yaml

from dexray.cluster.errors import UserError
from dexray.cluster.rundir import atomic_write_text

T = TypeVar("T")

_NONE_TYPE = type(None)


def load_config(cls: type[T], yaml_path: str | Path | None = None, overrides: Iterable[str] = ()) -> T:
    """Build a `cls` from its defaults, `yaml_path` (if given) and `key.path=value` overrides."""
    data: dict[str, Any] = {}
    if yaml_path is not None:
        data = _read_yaml(Path(yaml_path))
    where = f" in {yaml_path}" if yaml_path is not None else ""
    _check_keys(cls, data, "", where)
    for item in overrides:
        key, raw = _split_override(item)
        _set_path(cls, data, key, raw)
    return _build(cls, data, "", where)


def resume_config_path(resume: str | Path, config: str | Path | None, what: str) -> Path:
    """The config a resumed run continues with: ``config`` if given, else the run directory's own
    config.yaml; a missing one means ``resume`` is not a ``what`` run directory (a UserError)."""
    path = Path(config or Path(resume) / "config.yaml")
    if not path.is_file():
        raise UserError(f"{resume} is not a {what} run directory (no config.yaml)")
    return path


def config_from_dict(cls: type[T], d: Mapping[str, Any]) -> T:
    """Build a `cls` from a nested mapping; absent keys keep their defaults."""
    _check_keys(cls, d, "", "")
    return _build(cls, d, "", "")


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of builtins (tuples become lists, paths strings), ready for YAML."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"expected a dataclass instance, got {type(cfg).__name__}")
    return _plain(cfg)


def save_config(cfg: Any, path: str | Path) -> Path:
    """Write `cfg` as YAML atomically; `load_config(type(cfg), path)` reads it back unchanged."""
    text = yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=False)
    return atomic_write_text(Path(path), text)


# ---------------------------------------------------------------------------------------------
# Reading input


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise UserError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"malformed YAML in {path}{at}: {getattr(e, 'problem', e)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"config file {path} must hold a mapping at top level, not {type(data).__name__}")
    return data


def _split_override(item: str) -> tuple[str, str]:
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UserError(f"--set expects key.path=value, got {item!r}")
    return key, raw


def _parse_scalar(raw: str) -> Any:
    """YAML's reading of one --set value (`3`, `1.5e-3`, `true`, `null`, `[1, 2]`, `{a: 1}`)."""
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


# ---------------------------------------------------------------------------------------------
# Schema walking


def _fields(cls: type) -> dict[str, Any]:
    """Init field names of dataclass `cls` mapped to their resolved types."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def _unknown(key: str, known: Iterable[str], prefix: str, where: str) -> UserError:
    full = prefix + key
    close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.6)
    hint = f" (did you mean {', '.join(repr(prefix + c) for c in close)}?)" if close else ""
    return UserError(f"unknown config key {full!r}{where}{hint}")


def _section_type(tp: Any) -> Any:
    """The dataclass or mapping type inside `tp` (unwrapping Optional), or None for a leaf."""
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) in (dict, Mapping) or tp is dict:
        return tp
    if _is_union(tp):
        inner = [a for a in typing.get_args(tp) if a is not _NONE_TYPE]
        if len(inner) == 1:
            return _section_type(inner[0])
    return None


def _check_keys(cls: type, data: Mapping[str, Any], prefix: str, where: str) -> None:
    """Reject unknown keys anywhere under `data`, naming the full dotted key."""
    fields = _fields(cls)
    for key, value in data.items():
        if key not in fields:
            raise _unknown(str(key), fields, prefix, where)
        sub = _section_type(fields[key])
        if dataclasses.is_dataclass(sub) and isinstance(value, Mapping):
            _check_keys(sub, value, f"{prefix}{key}.", where)


def _set_path(cls: type, data: dict[str, Any], key: str, raw: str) -> None:
    """Apply one override `key=raw` into the nested dict `data`, checking the path on the way."""
    parts = key.split(".")
    tp: Any = cls
    node = data
    for i, part in enumerate(parts):
        prefix = ".".join(parts[:i]) + ("." if i else "")
        last = i == len(parts) - 1
        if dataclasses.is_dataclass(tp):
            fields = _fields(tp)
            if part not in fields:
                raise _unknown(part, fields, prefix, " (from --set)")
            field_tp = fields[part]
        elif typing.get_origin(tp) in (dict, Mapping) or tp is dict:
            args = typing.get_args(tp)
            field_tp = args[1] if len(args) == 2 else Any
        else:
            raise UserError(f"--set {key}: {prefix.rstrip('.')!r} is a value, not a section")
        if last:
            value: Any = raw if _wants_raw_string(field_tp, raw) else _parse_scalar(raw)
            _check_keys_if_dataclass(field_tp, value, prefix + part + ".")
            if isinstance(value, Mapping) and isinstance(node.get(part), Mapping):
                value = _deep_merge(node[part], value)
            node[part] = value
            return
        sub = _section_type(field_tp)
        if sub is None:
            raise UserError(f"--set {key}: {prefix + part!r} is a value, not a section")
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node, tp = child, sub


def _check_keys_if_dataclass(tp: Any, value: Any, prefix: str) -> None:
    sub = _section_type(tp)
    if dataclasses.is_dataclass(sub) and isinstance(value, Mapping):
        _check_keys(sub, value, prefix, " (from --set)")


def _deep_merge(base: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in new.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def _wants_raw_string(tp: Any, raw: str) -> bool:
    """A --set value for a str field is taken verbatim (`name=1.10` stays "1.10")."""
    if tp is str:
        return True
    if _is_union(tp):
        args = typing.get_args(tp)
        if str in args:
            return not (_NONE_TYPE in args and raw.strip() in ("null", "~", ""))
    return False


# ---------------------------------------------------------------------------------------------
# Building and coercion


def _build(cls: type[T], data: Mapping[str, Any], prefix: str, where: str) -> T:
    fields = _fields(cls)
    kwargs: dict[str, Any] = {}
    defaults = {f.name: f for f in dataclasses.fields(cls)}
    for name, tp in fields.items():
        key = prefix + name
        if name in data:
            value = data[name]
            sub = _section_type(tp)
            if dataclasses.is_dataclass(sub) and isinstance(value, Mapping):
                base = _default_dict(defaults[name])
                kwargs[name] = _build(sub, _deep_merge(base, value), key + ".", where)
            else:
                kwargs[name] = _coerce(value, tp, key, where)
        elif _has_default(defaults[name]):
            continue
        else:
            raise UserError(f"missing required config key {key!r}{where}")
    return cls(**kwargs)


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _default_dict(f: dataclasses.Field) -> dict[str, Any]:
    """The default of a nested-dataclass field as a dict, so a partial mapping merges into it."""
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    elif f.default is not dataclasses.MISSING:
        value = f.default
    else:
        return {}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {fl.name: getattr(value, fl.name) for fl in dataclasses.fields(value) if fl.init}
    return {}


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) is Union or isinstance(tp, types.UnionType)


def _describe(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _fail(value: Any, tp: Any, key: str, where: str) -> UserError:
    return UserError(
        f"config key {key!r}{where}: expected {_describe(tp)}, got {value!r} ({type(value).__name__})"
    )


def _coerce(value: Any, tp: Any, key: str, where: str) -> Any:
    """`value` converted to field type `tp`, or a UserError naming `key`."""
    if tp is Any:
        return value
    if _is_union(tp):
        args = typing.get_args(tp)
        if value is None and _NONE_TYPE in args:
            return None
        for arg in args:
            if arg is _NONE_TYPE:
                continue
            try:
                return _coerce(value, arg, key, where)
            except UserError:
                continue
        raise _fail(value, tp, key, where)
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
        choices = ", ".join(repr(a) for a in typing.get_args(tp))
        raise UserError(f"config key {key!r}{where}: {value!r} is not one of {choices}")
    if origin in (tuple, list, dict) or tp in (tuple, list, dict):
        return _coerce_container(value, tp, key, where)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, Mapping):
            _check_keys(tp, value, key + ".", where)
            return _build(tp, value, key + ".", where)
        raise _fail(value, tp, key, where)
    return _coerce_scalar(value, tp, key, where)


def _coerce_container(value: Any, tp: Any, key: str, where: str) -> Any:
    origin = typing.get_origin(tp) or tp
    args = typing.get_args(tp)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise _fail(value, tp, key, where)
        kt, vt = args if len(args) == 2 else (Any, Any)
        return {_coerce(k, kt, key, where): _coerce(v, vt, f"{key}.{k}", where) for k, v in value.items()}
    if not isinstance(value, list | tuple):
        raise _fail(value, tp, key, where)
    if origin is list:
        et = args[0] if args else Any
        return [_coerce(v, et, f"{key}[{i}]", where) for i, v in enumerate(value)]
    if not args:
        return tuple(value)
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_coerce(v, args[0], f"{key}[{i}]", where) for i, v in enumerate(value))
    if len(value) != len(args):
        raise UserError(f"config key {key!r}{where}: expected {len(args)} items, got {len(value)}: {value!r}")
    return tuple(_coerce(v, t, f"{key}[{i}]", where) for i, (v, t) in enumerate(zip(value, args)))


def _coerce_scalar(value: Any, tp: Any, key: str, where: str) -> Any:
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in ("true", "false"):
            return value.strip().lower() == "true"
        raise _fail(value, tp, key, where)
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        number = _as_float(value)
        if number is not None and number.is_integer():
            return int(number)
        raise _fail(value, tp, key, where)
    if tp is float:
        number = _as_float(value)
        if number is not None:
            return number
        raise _fail(value, tp, key, where)
    if tp is str:
        if isinstance(value, str):
            return value
        if isinstance(value, int | float) and not isinstance(value, bool):
            return str(value)
        raise _fail(value, tp, key, where)
    if tp is Path or (isinstance(tp, type) and issubclass(tp, Path)):
        if isinstance(value, str | Path):
            return tp(value)
        raise _fail(value, tp, key, where)
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise _fail(value, tp, key, where)


def _as_float(value: Any) -> float | None:
    """A number from an int, a float, or a numeric string (YAML 1.1 reads `1e6` as a string)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.replace("_", ""))
        except ValueError:
            return None
    return None


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value
