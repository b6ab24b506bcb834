"""Plugin parameters: dataclasses whose fields carry their help and bounds, nested in groups.

A plugin's ``Params`` subclasses :class:`Params` and declares each field with :func:`param`
(default, one line of help, optional bounds or choices) or a nested group with :func:`group`::

    @dataclass
    class GridParams(Params):
        size: float = param(0.6, "cell side (m)", gt=0)
        backend: BackendParams = group(BackendParams, "loop closure and pose graph")

Values arrive as TOML tables (``[poses.backend] loop_every = 5``) or ``--set`` names with dots
(``poses.backend.loop_every=5``); strings are coerced to the field's type. An unknown name, a value
of the wrong type or one out of bounds raises :class:`H4loError` naming where it came from.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass, field, fields
from typing import Any, Iterator, Mapping

from h4lo.errors import H4loError

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}
_BOUNDS = {"gt": (">", lambda v, b: v > b), "ge": (">=", lambda v, b: v >= b),
           "lt": ("<", lambda v, b: v < b), "le": ("<=", lambda v, b: v <= b)}


def param(default: Any, help: str, *, gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None, choices: tuple | None = None,
          finite: bool = True) -> Any:
    """A parameter field: its default, one line of help, and the bounds its value must keep.

    Numbers must be finite unless ``finite=False`` (e.g. NaN meaning "from the manifest")."""
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    metadata = {"help": help, "bounds": bounds, "choices": choices, "finite": finite}
    if isinstance(default, (list, dict, set)):
        return field(default_factory=lambda: type(default)(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def group(cls: type, help: str) -> Any:
    """A nested group of parameters (itself a :class:`Params` dataclass) with its defaults."""
    return field(default_factory=cls, metadata={"help": help, "group": True})


class Params:
    """Base of every plugin's parameters: ``__post_init__`` checks each field's declared bounds,
    then :meth:`check` the rules that tie several fields together (override it)."""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            _check_field(f, getattr(self, f.name))
        self.check()

    def check(self) -> None:
        """Rules over several fields; raise ``ValueError("expected ...")`` when one is broken."""


def _check_field(f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    if meta.get("group") or isinstance(value, bool) or not isinstance(value, (int, float)):
        if meta.get("choices") is not None and value not in meta["choices"]:
            raise ValueError(f"expected {f.name} to be one of {', '.join(map(str, meta['choices']))}, got {value!r}")
        return
    if meta.get("finite", True) and not math.isfinite(value):
        raise ValueError(f"expected {f.name} to be a finite number, got {value!r}")
    for kind, bound in meta.get("bounds", {}).items():
        sign, holds = _BOUNDS[kind]
        if not math.isnan(value) and not holds(value, bound):
            raise ValueError(f"expected {f.name} {sign} {bound}, got {value!r}")
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ValueError(f"expected {f.name} to be one of {', '.join(map(str, meta['choices']))}, got {value!r}")


@dataclass(frozen=True)
class ParamInfo:
    """One parameter as documented: dotted name, type, default and help."""

    name: str
    type: str
    default: Any
    help: str


def describe(cls: type, prefix: str = "") -> list[ParamInfo]:
    """Every parameter of a Params class (nested groups flattened to dotted names), in order."""
    hints = typing.get_type_hints(cls)
    found: list[ParamInfo] = []
    for f in fields(cls):
        if not f.init:
            continue
        if f.metadata.get("group"):
            found += describe(hints[f.name], f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)  # type: ignore[misc]
        found.append(ParamInfo(prefix + f.name, _type_name(hints.get(f.name, str)), default,
                               f.metadata.get("help", "")))
    return found


def _type_name(kind: Any) -> str:
    if typing.get_origin(kind) is typing.Literal:
        return "|".join(map(str, typing.get_args(kind)))
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(kind))
    return getattr(kind, "__name__", str(kind))


def _leaves(values: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Dotted (name, value) pairs from nested mappings (TOML tables) and dotted keys alike."""
    for key, value in values.items():
        if isinstance(value, Mapping):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield prefix + str(key), value


def build(cls: type, values: Mapping[str, Any], where: str, owner: str = "") -> Any:
    """An instance of the Params class ``cls``: defaults overridden by ``values``.

    ``where`` names the source in messages (``--set poses``, ``h4lo.toml [poses]``); ``owner``
    names the plugin. Raises H4loError on an unknown name, a wrong type or a rejected value."""
    known = {p.name for p in describe(cls)}
    nested: dict[str, Any] = {}
    for name, value in _leaves(values):
        if name not in known:
            raise H4loError(f"{where}.{name}: unknown parameter{f' of {owner!r}' if owner else ''}; {_suggest(name, known)}")
        nested[name] = value
    try:
        return _construct(cls, nested, where)
    except (ValueError, TypeError) as exc:
        raise H4loError(f"{where}: {exc}") from None


def _construct(cls: type, values: Mapping[str, Any], where: str, prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in fields(cls):
        if not f.init:
            continue
        name = prefix + f.name
        if f.metadata.get("group"):
            if any(key.startswith(name + ".") for key in values):
                kwargs[f.name] = _construct(hints[f.name], values, where, name + ".")
        elif name in values:
            kwargs[f.name] = coerce(values[name], hints.get(f.name, str), f"{where}.{name}")
    return cls(**kwargs)


def _suggest(name: str, known: set[str]) -> str:
    leaf = name.rsplit(".", 1)[-1]
    moved = sorted(k for k in known if k.rsplit(".", 1)[-1] == leaf)
    close = moved or difflib.get_close_matches(name, sorted(known), n=3)
    if close:
        return f"did you mean {' or '.join(close)}?"
    return f"known: {', '.join(sorted(known)) or 'none'}"


def coerce(value: Any, kind: Any, where: str) -> Any:
    """Convert a --set string (or a TOML value) to the field's declared type."""
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if value is None or (isinstance(value, str) and value.lower() in ("none", "")):
            if type(None) in args:
                return None
        inner = [a for a in args if a is not type(None)]
        return coerce(value, inner[0], where) if inner else value
    if origin is typing.Literal:
        if value not in args:
            raise H4loError(f"{where}: expected one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if kind is bool:
        if isinstance(value, bool):
            return value
        text = str(value).lower()
        if text in _TRUE | _FALSE:
            return text in _TRUE
        raise H4loError(f"{where}: expected true or false, got {value!r}")
    if kind in (int, float):
        article = "an" if kind is int else "a"
        if isinstance(value, bool) or (kind is int and isinstance(value, float)):
            raise H4loError(f"{where}: expected {article} {kind.__name__}, got {value!r}")
        try:
            return kind(value)
        except (TypeError, ValueError, OverflowError):
            raise H4loError(f"{where}: expected {article} {kind.__name__}, got {value!r}") from None
    if kind is str:
        if isinstance(value, (dict, list)):
            raise H4loError(f"{where}: expected a string, got {value!r}")
        return str(value)
    if origin in (tuple, list):
        nested = bool(args) and typing.get_origin(args[0]) in (tuple, list)
        sep = ";" if nested else ","  # a list of lists from --set: "1,2;3,4"
        items = value if isinstance(value, (list, tuple)) else [v for v in str(value).split(sep) if v.strip()]
        element = args[0] if args else str
        return origin(coerce(v, element, where) for v in items)
    return value


def make_params(plugin: Any, values: Mapping[str, Any], where: str) -> Any:
    """The plugin's Params from its defaults overridden by ``values`` (see :func:`build`)."""
    return build(plugin.Params, values, where, getattr(plugin, "name", ""))


def params_dict(params: Any) -> dict[str, Any]:
    """Parameters as a plain (nested) dictionary, for provenance and display."""
    return dataclasses.asdict(params)


def parse_dotted_sets(items: tuple[str, ...] | list[str], head: str, example: str) -> dict[str, dict[str, str]]:
    """Parse ``--set HEAD.param=value`` options into ``{head: {param: value}}``; ``param`` may itself
    hold dots (a nested group). ``head`` names the first part in messages (``stage``, ``section``)."""
    parsed: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        first, dot, name = key.strip().partition(".")
        if not sep or not dot or not name:
            raise H4loError(f"--set {item!r}: expected {head}.param=value (e.g. {example})")
        parsed.setdefault(first, {})[name] = value.strip()
    return parsed
