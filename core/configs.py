"""Typed dataclass configs: field docstrings, strict loading, presets as overrides, CLI flags.

Every configurable part of the project is a ``@dataclass`` whose fields carry a docstring written
directly under them (the nerfstudio style)::

    @dataclass
    class RenderConfig:
        resolution: int = 64
        \"\"\"Image width and height in pixels.\"\"\"

This module turns such classes into

* strict loaders (:func:`from_dict`): an unknown key is an :class:`InputError` that names the key,
  where it was found, and the closest valid key;
* presets (:func:`apply_overrides`): a preset is a *dict of dotted overrides* on the base config,
  never a copy of it;
* command-line flags (:func:`add_arguments` / :func:`overrides_from_args`): ``--train.lr 1e-3``
  with the field docstring as help text;
* content ids (:func:`config_id`): a short hash of the resolved config, for caching.

Values are checked where the config is made: every config class checks its fields in
``__post_init__`` (with :func:`require`), so loading, overriding and building in code all check
the same way; :func:`merge_overrides` lets several layers of overrides build a config once.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import difflib
import functools
import hashlib
import inspect
import json
import textwrap
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

from core.errors import InputError

T = TypeVar("T")


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Docstrings written under each field of dataclass ``cls`` (inherited ones included)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
        for stmt, nxt in zip(body, body[1:] + [None]):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check/convert a plain value (from TOML/JSON/CLI) to field type ``tp``."""
    tp, optional = _unwrap_optional(tp)
    if value is None:
        if optional:
            return None
        raise InputError(f"{where} must not be empty")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise InputError(f"{where} must be a table of settings, got {value!r}")
        return from_dict(tp, value, where=where)
    origin = get_origin(tp)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise InputError(f"{where} must be one of {', '.join(map(repr, choices))}; got {value!r}")
        return value
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise InputError(f"{where} must be a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if origin is tuple and args:
            if len(args) != len(value):
                raise InputError(f"{where} must have {len(args)} entries, got {len(value)}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        return [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise InputError(f"{where} must be a table, got {value!r}")
        return dict(value)
    if tp is bool:
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        if not isinstance(value, bool):
            raise InputError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool):
            raise InputError(f"{where} must be an integer, got {value!r}")
        try:
            as_float = float(value)
        except (TypeError, ValueError):
            raise InputError(f"{where} must be an integer, got {value!r}") from None
        if not as_float.is_integer():
            raise InputError(f"{where} must be an integer, got {value!r}")
        return int(as_float)
    if tp is float:
        if isinstance(value, bool):
            raise InputError(f"{where} must be a number, got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise InputError(f"{where} must be a number, got {value!r}") from None
    if tp is str:
        if not isinstance(value, str):
            raise InputError(f"{where} must be text, got {value!r}")
        return value
    if tp is Path:
        return Path(value)
    return value


def _unknown_key(key: str, valid: list[str], where: str) -> InputError:
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else f" (valid keys: {', '.join(sorted(valid))})"
    full = f"{where}.{key}" if where else key
    return InputError(f"unknown config key {full!r}{hint}")


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from plain ``data``; unknown keys and wrong types are InputErrors."""
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            raise _unknown_key(key, names, where)
        kwargs[key] = _coerce(value, hints[key], f"{where}.{key}" if where else key)
    return cls(**kwargs)


def to_dict(obj: Any) -> Any:
    """Plain (JSON/TOML-ready) form of a config: tuples become lists, Paths strings."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


def apply_overrides(cfg: T, overrides: dict[str, Any], where: str = "") -> T:
    """Return a copy of ``cfg`` with dotted-key ``overrides`` (``{"train.lr": 1e-3}``) applied.

    Nested tables (``{"train": {"lr": 1e-3}}``) work too.  Unknown keys raise InputError.
    """
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        elif isinstance(value, dict) and dataclasses.is_dataclass(getattr(cfg, head, None)):
            nested.setdefault(head, {}).update(value)
        else:
            nested[head] = value
    hints = _hints(type(cfg))
    names = [f.name for f in dataclasses.fields(cfg)]  # type: ignore[arg-type]
    changes = {}
    for key, value in nested.items():
        if key not in names:
            raise _unknown_key(key, names, where)
        label = f"{where}.{key}" if where else key
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = apply_overrides(current, value, where=label)
        else:
            changes[key] = _coerce(value, hints[key], label)
    return dataclasses.replace(cfg, **changes)  # type: ignore[type-var]


def _nested(cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` of config class ``cls`` as nested tables wherever a key leads into a nested
    config (dotted ``"train.lr"`` or a table ``{"train": {...}}``); other values (dict-typed fields
    included) and unknown keys stay as they are, for :func:`apply_overrides` to judge."""
    hints = _hints(cls)
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        sub = _unwrap_optional(hints[head])[0] if head in hints else None
        if dataclasses.is_dataclass(sub) and (rest or isinstance(value, dict)):
            table = _nested(sub, {rest: value} if rest else value)  # type: ignore[arg-type]
            out[head] = _merged(sub, out.get(head, {}), table)  # type: ignore[arg-type]
        else:
            out[key] = value
    return out


def _merged(cls: type, base: dict[str, Any], own: dict[str, Any]) -> dict[str, Any]:
    """Nested overrides ``base`` updated with ``own``: nested configs merged key by key, any other
    value replaced."""
    hints = _hints(cls)
    out = dict(base)
    for key, value in own.items():
        sub = _unwrap_optional(hints[key])[0] if key in hints else None
        both_tables = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merged(sub, out[key], value) if dataclasses.is_dataclass(sub) and both_tables else value  # type: ignore[arg-type]
    return out


def merge_overrides(cls: type, *layers: dict[str, Any]) -> dict[str, Any]:
    """Layers of overrides of config class ``cls`` (dotted or nested, as :func:`apply_overrides`
    takes them) as one, later layers winning key by key. Applying it once gives what applying the
    layers one after another gives, but builds (and so checks) the config once: a layer that only
    makes sense with the next one (a model in a file, its view count on the command line) is fine."""
    out: dict[str, Any] = {}
    for layer in layers:
        out = _merged(cls, out, _nested(cls, layer))
    return out


def require(ok: bool, message: str) -> None:
    """The check of a config's ``__post_init__``: InputError ``message`` unless ``ok``.

    Every config dataclass checks its values in ``__post_init__`` (so a config that exists is a
    valid one, however it was made: loaded, overridden, or built in code); a check across nested
    configs belongs to the config that holds them."""
    if not ok:
        raise InputError(message)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes an InputError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such config file", path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (TOML files are UTF-8): byte {exc.start} is {exc.object[exc.start]:#04x}",
                         path) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path) from None


def merge_tables(base: dict[str, Any], own: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated with ``own``, tables (dicts) merged key by key at every depth; any other
    value of ``own`` (lists included) replaces the base's. Neither argument is changed."""
    out = dict(base)
    for key, value in own.items():
        out[key] = merge_tables(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config_file(cls: type[T], path: str | Path) -> T:
    """A ``cls`` config read from the TOML file ``path``; errors name the file and the dotted key apart
    (``cfg.toml: unknown config key 'hieght' ...``)."""
    data = load_toml(path)
    try:
        return from_dict(cls, data)
    except InputError as exc:
        raise InputError(exc.message, path) from None


def config_id(obj: Any, length: int = 12) -> str:
    """A short content hash of a config (or any JSON-able value): equal configs, equal ids."""
    blob = json.dumps(to_dict(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


# --------------------------------------------------------------------------------------------
# Command-line flags generated from a config class.
# --------------------------------------------------------------------------------------------


def _flag_type(tp: Any) -> dict[str, Any]:
    tp, _ = _unwrap_optional(tp)
    origin = get_origin(tp)
    if origin is Literal:
        return {"choices": list(get_args(tp)), "type": type(get_args(tp)[0])}
    if tp is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin in (tuple, list):
        return {"type": str, "metavar": "A,B,…"}
    if tp in (int, float, str):
        return {"type": tp}
    return {"type": str}


def add_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    prefix: str = "",
    skip: tuple[str, ...] = (),
) -> None:
    """Add one ``--prefix.field`` flag per (nested) field of ``cls``; help = field docstring.

    Flags default to "not given", so only what the user typed overrides the config.
    """
    docs = field_docs(cls)
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        if name in skip or f.name.startswith("_"):
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(_unwrap_optional(tp)[0]):
            add_arguments(parser, _unwrap_optional(tp)[0], prefix=f"{name}.", skip=skip)
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        )
        help_text = docs.get(f.name, "")
        help_text = f"{help_text} (default: {to_dict(default)!r})" if help_text else f"default: {default!r}"
        kwargs = _flag_type(tp)
        if "action" not in kwargs and "choices" not in kwargs:
            kwargs.setdefault("metavar", f.name.upper())
        flags = [f"--{name}"]
        if kwargs.get("action") is argparse.BooleanOptionalAction and "_" in f.name:
            flags.append(f"--{prefix}{f.name.replace('_', '-')}")  # switches read well with dashes: --strict-materials
        parser.add_argument(
            *flags, dest=f"cfg:{name}", default=argparse.SUPPRESS,
            help=help_text.replace("%", "%%"), **kwargs,
        )


class StoreOnce(argparse._StoreAction):
    """A flag that may be given once: with aliases (``--res`` / ``--resolution``) a second value
    would otherwise silently replace the first."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[override]
        if hasattr(namespace, self.dest):
            parser.error(f"{'/'.join(self.option_strings)} given twice (last: {option_string} {values})")
        super().__call__(parser, namespace, values, option_string)


def _generated_flag(parser: argparse.ArgumentParser, field: str) -> argparse.Action:
    """The action :func:`add_arguments` made for ``field``."""
    return next(a for a in parser._actions if a.dest == f"cfg:{field}")


def add_alias(parser: argparse.ArgumentParser, alias: str, field: str) -> None:
    """Make ``alias`` (e.g. ``--res``) another name of the generated flag ``--field``; either may be given once."""
    action = _generated_flag(parser, field)
    action.__class__ = StoreOnce
    action.option_strings.append(alias)
    parser._option_string_actions[alias] = action
    action.help = f"{action.help} (alias {alias})"


def add_switch_alias(parser: argparse.ArgumentParser, alias: str, field: str) -> None:
    """Make ``alias`` / ``--no-<alias>`` other names of the generated on/off flag ``--field``."""
    action = _generated_flag(parser, field)
    negative = "--no-" + alias[2:]
    for name in (alias, negative):
        action.option_strings.append(name)
        parser._option_string_actions[name] = action
    action.help = f"{action.help} (alias {alias} / {negative})"


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted overrides the user typed, for :func:`apply_overrides`."""
    return {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg:")}
