"""Lists of dataclass (or NamedTuple) objects as columns, for sending between processes (:mod:`.hosts`).

Pickling N commands or plans one object at a time pickles every small array of each on its own
(header, dtype, bytes: a few µs each), on both sides of the pipe. :func:`columns` turns a list of
objects of one record class into one column per field instead: arrays of one shape and dtype stacked
into one array, nested records as columns of their own, anything else as a list; :func:`rows`
makes the objects again with equal fields (an array field a row of its stacked column), as their
constructors would. The values are copied exactly, so a run is the same whichever way its objects
travel.
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass

import numpy as np

STACKED, NESTED, LISTED = 0, 1, 2  #: how a field travels


def _is_named_tuple(cls) -> bool:
    return issubclass(cls, tuple) and hasattr(cls, "_fields")


def _field_names(cls) -> list[str]:
    """The fields a record's constructor takes: a NamedTuple's, or a dataclass' init fields."""
    return list(cls._fields) if _is_named_tuple(cls) else [f.name for f in fields(cls) if f.init]


def columns(objects: list, empty: frozenset = frozenset()) -> tuple:
    """The objects (one dataclass or NamedTuple, at least one) as (class, ((field, how, column), ...));
    fields named in ``empty`` (at any depth) are not sent: they come back as empty arrays."""
    cls = type(objects[0])
    out = []
    for name in _field_names(cls):
        if name in empty:
            out.append((name, STACKED, np.zeros((len(objects), 0))))
            continue
        values = [getattr(o, name) for o in objects]
        first = values[0]
        if (is_dataclass(first) or _is_named_tuple(type(first))) and all(type(v) is type(first) for v in values):
            out.append((name, NESTED, columns(values, empty)))
        elif isinstance(first, np.ndarray) and all(
                isinstance(v, np.ndarray) and v.shape == first.shape and v.dtype == first.dtype for v in values):
            out.append((name, STACKED, np.stack(values)))
        else:
            out.append((name, LISTED, values))
    return cls, tuple(out)


def rows(packed: tuple) -> list:
    """The objects of :func:`columns`, made again (in order) by their constructors."""
    cls, cols = packed
    names = [name for name, _, _ in cols]
    values = [rows(col) if how == NESTED else list(col) for _, how, col in cols]  # stacked: its rows (views)
    if _is_named_tuple(cls):
        return [cls._make(one) for one in zip(*values)]
    return [cls(**dict(zip(names, one))) for one in zip(*values)]
