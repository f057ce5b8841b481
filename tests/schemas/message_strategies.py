"""Hypothesis strategies for any msgspec Struct, derived from its declared types and limits.

Built from `msgspec.inspect`, so a new message or field is covered without editing tests.
Collections are kept small (the limits themselves are tested separately).
"""

from __future__ import annotations

from typing import Any

import msgspec
import msgspec.inspect as mi
from hypothesis import strategies as st

from dqpid.schemas.messages import ID_PATTERN

SMALL = 3  # items per generated collection
_INT_MAX = 2**63 - 1
# hypothesis does not generate from lookaheads; this is ID_PATTERN without its "(?!\n)".
_ID_STRATEGY = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,15}", fullmatch=True)


def _ints(t: mi.IntType) -> st.SearchStrategy[int]:
    lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else -_INT_MAX)
    hi = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else _INT_MAX)
    return st.integers(min_value=lo, max_value=hi)


def _text(t: mi.StrType) -> st.SearchStrategy[str]:
    if t.pattern == ID_PATTERN:
        return _ID_STRATEGY
    if t.pattern is not None:
        raise NotImplementedError(f"no strategy for pattern {t.pattern!r}")
    return st.text(max_size=min(t.max_length or 20, 20))


def strategy_for(t: mi.Type) -> st.SearchStrategy[Any]:
    """Valid values of one msgspec type (finite floats within bounds, ids from the id pattern)."""
    if isinstance(t, mi.FloatType):
        return st.floats(min_value=t.ge, max_value=t.le, allow_nan=False, allow_infinity=False)
    if isinstance(t, mi.IntType):
        return _ints(t)
    if isinstance(t, mi.StrType):
        return _text(t)
    if isinstance(t, mi.BoolType):
        return st.booleans()
    if isinstance(t, mi.LiteralType):
        return st.sampled_from(t.values)
    if isinstance(t, mi.VarTupleType):
        size = min(t.max_length if t.max_length is not None else SMALL, SMALL)
        return st.lists(strategy_for(t.item_type), max_size=size).map(tuple)
    if isinstance(t, mi.DictType):
        return st.dictionaries(strategy_for(t.key_type), strategy_for(t.value_type),
                               max_size=SMALL)
    if isinstance(t, mi.NoneType):
        return st.none()
    if isinstance(t, mi.UnionType):
        return st.one_of(*(strategy_for(u) for u in t.types))
    if isinstance(t, mi.StructType):
        fields = {f.name: strategy_for(f.type) for f in t.fields}
        return st.builds(t.cls, **fields)
    raise NotImplementedError(f"no strategy for {t!r}")


def messages_of(cls: type[msgspec.Struct]) -> st.SearchStrategy[Any]:
    return strategy_for(mi.type_info(cls))
