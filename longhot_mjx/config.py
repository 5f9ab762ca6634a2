"""Typed configs as data: frozen dataclasses loaded from YAML, overridden by dotted keys (host-only).

A config is a (frozen) dataclass whose fields carry type annotations. `load_config` starts from the
dataclass defaults, merges a YAML file into them (nested dataclasses merge key by key), applies command-line
overrides such as ``ppo.lr=2.5e-4`` (the value is parsed as YAML data, never code; anchors and aliases are
refused) and validates every value against its annotation. Supported annotations: ``int``, ``float`` (ints
are widened; NaN and infinities are refused), ``bool``, ``str``, ``Literal[...]`` choices, ``X | None`` and
unions, ``tuple[X, ...]``, ``tuple[X, Y]``, ``list[X]``, ``dict[K, V]``, nested dataclasses, ``Any``. Every
problem raises `ConfigError` naming the dotted key and where the value came from (the file, an override, or
the defaults of a class).

`to_dict` gives the JSON-ready form (tuples become lists), `config_from_dict` is its inverse, and
`save_config_json` writes it atomically beside a checkpoint or a result.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import os
import re
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from longhot_mjx.errors import ConfigError

T = TypeVar("T")

# YAML 1.1 reads "1e-3" (no dot) as a string; such strings are accepted for float fields.
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def load_config(cls: type[T], path: str | os.PathLike | None = None, overrides: Iterable[str] = ()) -> T:
    """Build a `cls` config: defaults, then the YAML file at `path` (if any), then dotted `overrides`.

    Args:
      cls: a dataclass type whose fields all have defaults (or are given by the file).
      path: a YAML (or JSON) file holding a mapping of field names; None for defaults only.
      overrides: strings ``"key.sub=value"``; later ones win.
    Raises:
      ConfigError: unreadable file, unknown key, wrong type, malformed override, missing value.
    """
    raw = _defaults(cls)
    sources: dict[str, str] = {}
    if path is not None:
        _merge(cls, raw, _read_yaml(path), "", str(path), sources)
    for text in overrides:
        key, value = _parse_override(text)
        nested: Any = value
        for part in reversed(key.split(".")):
            nested = {part: nested}
        _merge(cls, raw, nested, "", f"override {_shown(text)}", sources)
    return _build(cls, raw, "", _Provenance(sources, f"defaults of {cls.__name__}"))


def config_from_dict(cls: type[T], d: Mapping[str, Any], source: str = "<dict>") -> T:
    """Inverse of `to_dict`: a `cls` config from a (possibly partial) mapping; missing keys keep defaults."""
    raw = _defaults(cls)
    sources: dict[str, str] = {}
    _merge(cls, raw, d, "", source, sources)
    return _build(cls, raw, "", _Provenance(sources, f"defaults of {cls.__name__}"))


def override_config(config: T, overrides: Iterable[str] = (), prefix: str = "") -> T:
    """`config` (a dataclass instance) with dotted `overrides` applied and every value checked again.

    Args:
      overrides: strings ``"key.sub=value"`` relative to `config`; later ones win.
      prefix: how the keys are written where they came from (``"htp."`` for ``--set htp.KEY=VALUE``):
        messages name ``prefix + key``.
    Raises:
      ConfigError: an unknown key, a wrong type, a value the class refuses, a malformed override.
    """
    cls = type(config)
    raw = to_dict(config)
    sources: dict[str, str] = {}
    for text in overrides:
        key, value = _parse_override(text)
        nested: Any = value
        for part in reversed(key.split(".")):
            nested = {part: nested}
        _merge(cls, raw, nested, prefix, f"override {_shown(prefix + str(text))}", sources)
    return _build(cls, raw, prefix, _Provenance(sources, f"defaults of {cls.__name__}"))


def to_dict(config: Any) -> Any:
    """JSON-ready nested dict of a dataclass config (tuples become lists)."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, list | tuple):
        return [to_dict(v) for v in config]
    if isinstance(config, Mapping):
        return {k: to_dict(v) for k, v in config.items()}
    return config


def save_config_json(config: Any, path: str | os.PathLike) -> Path:
    """Write ``to_dict(config)`` as JSON to `path` atomically (temp file + rename); returns the path."""
    from longhot_mjx.files import write_text

    return write_text(path, json.dumps(to_dict(config), indent=2, allow_nan=False) + "\n")


# -- reading ------------------------------------------------------------------------------------

#: Largest config file read (the packaged ones are a few KB).
MAX_CONFIG_BYTES = 2**20


class _SafeLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` without anchors and aliases: a config never needs them, and a few nested aliases
    make a small file expand into billions of values for the checks below."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not allowed in configs", event.start_mark
            )
        return super().compose_node(parent, index)


def _yaml_load(text: str) -> Any:
    """`text` parsed as YAML data (never code: tags beyond YAML's own are refused)."""
    return yaml.load(text, Loader=_SafeLoader)  # noqa: S506 (a SafeLoader subclass)


def _one_line(err: Exception, limit: int = 300) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _shown(text: str, limit: int = 80) -> str:
    """`text` quoted for a message, shortened past `limit` characters (an override can be long)."""
    text = str(text)
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _read_yaml(path: str | os.PathLike) -> Mapping[str, Any]:
    try:
        if Path(path).is_dir():
            raise ConfigError(f"{path}: a folder, not a config file")
        size = Path(path).stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{path}: {size:,} bytes, larger than a config file may be ({MAX_CONFIG_BYTES:,})"
            )
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a config file (not UTF-8 text: {err.reason})") from None
    try:
        data = _yaml_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({_one_line(err)})") from None
    except RecursionError:
        raise ConfigError(f"{path}: not a config file (nested too deeply to read)") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: top level must be a mapping of keys, got {type(data).__name__}")
    return data


def read_config_file(path: str | os.PathLike) -> Mapping[str, Any]:
    """The mapping in the YAML (or JSON) config file `path`, as `load_config` reads it (`ConfigError`)."""
    return _read_yaml(path)


def _parse_override(text: str) -> tuple[str, Any]:
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override {_shown(text)}: malformed, expected 'key.sub=value'")
    try:
        return key, _yaml_load(value)
    except yaml.YAMLError as err:
        raise ConfigError(
            f"override {_shown(text)}: key {key!r}: value is not valid YAML ({_one_line(err)})"
        ) from None
    except RecursionError:
        raise ConfigError(f"override {_shown(text)}: key {key!r}: value nested too deeply") from None


# -- merging ------------------------------------------------------------------------------------


def _hints(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _dataclass_type(tp: Any) -> type | None:
    """The dataclass in `tp` (itself, or the one non-None member of an optional)."""
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return tp
    if _is_union(tp):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(members) == 1:
            return _dataclass_type(members[0])
    return None


def _defaults(cls: type) -> dict[str, Any]:
    """Plain-data defaults of `cls`; fields without a default are absent (nested dataclasses recurse)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = to_dict(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = to_dict(f.default_factory())
        else:
            sub = _dataclass_type(_hints(cls)[f.name])
            if sub is not None:
                out[f.name] = _defaults(sub)
    return out


def _merge(
    cls: type, raw: dict[str, Any], data: Mapping[str, Any], prefix: str, source: str, sources: dict[str, str]
) -> None:
    """Merge `data` into `raw` in place, checking keys against the fields of `cls`."""
    if not isinstance(data, Mapping):
        where = repr(prefix) if prefix else "the top level"
        raise ConfigError(f"{source}: key {where}: expected a mapping, got {type(data).__name__}")
    hints = _hints(cls)
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if key not in hints:
            close = difflib.get_close_matches(str(key), list(hints), n=1)
            hint = f" (did you mean {prefix + close[0]!r}?)" if close else ""
            raise ConfigError(
                f"{source}: unknown key {dotted!r}{hint}; known keys"
                f"{' of ' + repr(prefix[:-1]) if prefix else ''}: {', '.join(hints)}"
            )
        sub = _dataclass_type(hints[key])
        current = raw.get(key)
        if sub is not None and isinstance(value, Mapping) and isinstance(current, Mapping):
            nested = dict(current)
            _merge(sub, nested, value, f"{dotted}.", source, sources)
            raw[key] = nested
        else:
            raw[key] = value
            sources[dotted] = source
            for k in [k for k in sources if k.startswith(dotted + ".")]:
                del sources[k]


# -- validation ---------------------------------------------------------------------------------


@dataclasses.dataclass
class _Provenance:
    sources: dict[str, str]
    default: str

    def of(self, key: str) -> str:
        """Where the value at dotted `key` (or at its nearest enclosing key) came from."""
        base = key.split("[", 1)[0]
        while base:
            if base in self.sources:
                return self.sources[base]
            base = base.rpartition(".")[0]
        return self.default


def _build(cls: type[T], raw: Mapping[str, Any], prefix: str, prov: _Provenance) -> T:
    kwargs: dict[str, Any] = {}
    for name, tp in _hints(cls).items():
        key = f"{prefix}{name}"
        if name not in raw:
            raise ConfigError(f"{prov.of(key)}: key {key!r}: missing (the field has no default)")
        kwargs[name] = _convert(tp, raw[name], key, prov)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        # A check of the class that names its field ("max_steps must be ...") is blamed on where that
        # field's value came from.
        named = re.match(r"[A-Za-z_][\w.]*", str(err))
        field = named.group(0) if named else ""
        if field.split(".", 1)[0] in kwargs:
            raise ConfigError(f"{prov.of(prefix + field)}: key {prefix + field!r}: {err}") from None
        where = repr(prefix[:-1]) if prefix else cls.__name__
        raise ConfigError(f"{prov.of(prefix[:-1])}: {where}: invalid config ({err})") from None


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, key: str, prov: _Provenance) -> Any:
    """`value` checked against annotation `tp` (and converted: lists to tuples, ints to floats)."""

    def fail(expected: str) -> typing.NoReturn:
        raise ConfigError(
            f"{prov.of(key)}: key {key!r}: expected {expected}, got {value!r} ({type(value).__name__})"
        )

    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or tp is object:
        return value
    if _is_union(tp):
        if value is None:
            if type(None) in args:
                return None
            fail(_type_name(tp))
        members = [a for a in args if a is not type(None)]
        for member in members:
            try:
                return _convert(member, value, key, prov)
            except ConfigError:
                if len(members) == 1:
                    raise
        fail(_type_name(tp))
    if origin is typing.Literal:
        if any(value == a and type(value) is type(a) for a in args):
            return value
        fail("one of " + ", ".join(repr(a) for a in args))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            fail(f"a mapping for {tp.__name__}")
        raw = _defaults(tp)
        _merge(tp, raw, value, f"{key}.", prov.of(key), {})
        return _build(tp, raw, f"{key}.", prov)
    if tp is bool:
        return value if isinstance(value, bool) else fail("bool (true/false)")
    if tp is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else fail("int")
    if tp is float:
        number = None
        if isinstance(value, int | float) and not isinstance(value, bool):
            number = float(value) if not isinstance(value, int) or abs(value) < 2**1023 else math.inf
        elif isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
            number = float(value)
        if number is None:
            fail("float")
        if not math.isfinite(number):
            fail("a finite float")
        return number
    if tp is str:
        return value if isinstance(value, str) else fail("str")
    if tp in (tuple, list) or origin in (tuple, list):
        if not isinstance(value, list | tuple):
            fail(f"a list ({_type_name(tp)})")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                fail(f"{len(args)} items ({_type_name(tp)})")
            items = [
                _convert(a, v, f"{key}[{i}]", prov) for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, f"{key}[{i}]", prov) for i, v in enumerate(value)]
        return tuple(items) if (tp is tuple or origin is tuple) else items
    if tp is dict or origin is dict:
        if not isinstance(value, Mapping):
            fail(f"a mapping ({_type_name(tp)})")
        ktp, vtp = args if args else (Any, Any)
        return {
            _convert(ktp, k, f"{key}.{k}", prov): _convert(vtp, v, f"{key}.{k}", prov)
            for k, v in value.items()
        }
    if isinstance(tp, type):
        return value if isinstance(value, tp) else fail(tp.__name__)
    raise ConfigError(f"{prov.of(key)}: key {key!r}: unsupported annotation {tp!r}")
