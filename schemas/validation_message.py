"""msgspec's validation errors as the one-line "$.key.path: what" every config error takes."""

from __future__ import annotations

import difflib
import re
from typing import Any

import msgspec
import msgspec.inspect


def validation_message(exc: msgspec.ValidationError, root: type[msgspec.Struct]) -> str:
    """msgspec's "<what> - at `$.a.b`" as "$.a.b: <what>" ("$" for the top-level table), the
    form every scenario error takes. An unknown key gets the closest known one suggested (a
    typo is the usual cause), or the table it belongs to; a value outside a choice gets the
    choices listed."""
    m = re.fullmatch(r"(.*) - at `(\$[^`]*)`", str(exc), re.DOTALL)
    what, path = (m[1], m[2]) if m else (str(exc), "$")
    unknown = re.fullmatch(r"Object contains unknown field `([^`]*)`", what)
    if unknown:
        key = unknown[1]
        home = [t for t, keys in _tables(msgspec.inspect.type_info(root), "$") if key in keys]
        close = difflib.get_close_matches(key, _keys(_type_at(root, path)), n=1, cutoff=0.6)
        if home:  # a key of another table (e.g. written below the wrong [table] header)
            where = ("at the top level, above every [table]" if home[0] == "$"
                     else f"in [{home[0][2:]}]")
            what += f" (`{key}` belongs {where})"
        elif close:
            what += f" (did you mean `{close[0]}`?)"
    elif what.startswith("Invalid enum value"):
        info = _type_at(root, path)
        members = info.types if isinstance(info, msgspec.inspect.UnionType) else (info,)
        choices = [repr(v) for t in members if isinstance(t, msgspec.inspect.LiteralType)
                   for v in t.values]
        if any(isinstance(t, (msgspec.inspect.VarTupleType, msgspec.inspect.TupleType))
               for t in members):  # e.g. initial_gains: a name or the gains themselves
            choices.append("a list of numbers")
        if choices:
            what += f" (expected one of {', '.join(choices)})"
    return f"{path}: {what}"


def _items(info: Any) -> Any:
    """The type of a tuple's items (the first, for a fixed tuple), or `info` itself."""
    while isinstance(info, (msgspec.inspect.VarTupleType, msgspec.inspect.TupleType)):
        info = info.item_type if hasattr(info, "item_type") else info.item_types[0]
    return info


def _type_at(root: type[msgspec.Struct], path: str) -> Any:
    """The msgspec type at `path` ($.a.b[0]...) in the Struct tree `root` (None if unknown)."""
    info: Any = msgspec.inspect.type_info(root)
    for part in re.findall(r"\.(\w+)", path):
        info = _items(info)
        if not isinstance(info, msgspec.inspect.StructType):
            return None
        field = next((f for f in info.fields if f.encode_name == part), None)
        if field is None:
            return None
        info = field.type
    return _items(info)


def _keys(info: Any) -> list[str]:
    return [f.encode_name for f in info.fields] if isinstance(info,
                                                              msgspec.inspect.StructType) else []


def _tables(info: Any, path: str) -> list[tuple[str, list[str]]]:
    """(path, keys) of every table in a Struct tree, the root first."""
    info = _items(info)
    if not isinstance(info, msgspec.inspect.StructType):
        return []
    out = [(path, _keys(info))]
    for f in info.fields:
        out += _tables(f.type, f"{path}.{f.encode_name}")
    return out
