"""Packed float vectors, laid out from one table of named fields each: no offset is counted by hand.

The compiled kernels take flat float64 vectors (a step's output, a mapping row, limits, nominal masses);
each vector's layout is one ``Layout`` built from its fields in order, and every reader, Python or numba, takes
its offsets from there. numba reads module-level ints as compile-time constants, so a kernel's module binds
the offsets it needs once (``_X = OUT.X``), from the table, not from a count.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Field = tuple[str, int | tuple[str, ...]]


class Layout:
    """Offsets of a packed vector from ``(name, width)`` or ``(name, (member, ...))`` fields, in order.

    ``L.NAME`` is a field's first index and ``L.NAME_END`` one past its last (slice ``v[L.NAME : L.NAME_END]``);
    each member of a field is the index of its one element (``L.FLAGS``); ``L.SIZE`` is the vector's length.
    Every value is a plain int; names are unique across the whole table.
    """

    def __init__(self, name: str, *fields: Field) -> None:
        index: dict[str, int] = {}
        widths: dict[str, int] = {}
        off = 0

        def put(key: str, value: int) -> None:
            if key in index or key == "SIZE":
                raise ValueError(f"layout {name}: {key!r} named twice")
            index[key] = value

        for field, spec in fields:
            members: tuple[str, ...] = () if isinstance(spec, int) else tuple(spec)
            width = spec if isinstance(spec, int) else len(members)
            if width < 1:
                raise ValueError(f"layout {name}: field {field!r} has no elements")
            put(field, off)
            put(f"{field}_END", off + width)
            for k, member in enumerate(members):
                put(member, off + k)
            widths[field] = width
            off += width
        index["SIZE"] = off
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_fields", widths)
        # Plain instance attributes: the flight loop reads offsets at every step, and an attribute found in
        # __dict__ costs a fraction of a __getattr__ call.
        for key, value in index.items():
            object.__setattr__(self, key, value)

    def __getattr__(self, key: str) -> int:  # only called for a name that is not there
        raise AttributeError(f"layout {self.__dict__.get('name', '?')} has no field {key!r}")

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"layout {self.name} is read-only")

    def fields(self) -> Iterator[tuple[str, int, int]]:
        """(name, first index, width) of each field, in order."""
        for field, width in self._fields.items():
            yield field, self._index[field], width

    def pack(self, **values: ArrayLike) -> NDArray[np.float64]:
        """The vector (SIZE,) from every field or member by name (a field takes its width of numbers);
        ValueError if an element is given twice or not at all."""
        out = np.full(self._index["SIZE"], np.nan)
        seen = np.zeros(self._index["SIZE"], dtype=bool)
        for key, value in values.items():
            if key not in self._index or (key.endswith("_END") and key[:-4] in self._fields) or key == "SIZE":
                raise ValueError(f"layout {self.name}: no field {key!r}")
            first, width = self._index[key], self._fields.get(key, 1)
            arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
            if arr.shape != (width,):
                raise ValueError(f"layout {self.name}: {key} takes {width} numbers, got {arr.shape}")
            if seen[first : first + width].any():
                raise ValueError(f"layout {self.name}: {key} given twice")
            out[first : first + width] = arr
            seen[first : first + width] = True
        if not seen.all():
            missing = [f for f, a, w in self.fields() if not seen[a : a + w].all()]
            raise ValueError(f"layout {self.name}: missing {', '.join(missing)}")
        return out

    def __repr__(self) -> str:
        return f"Layout({self.name}: " + ", ".join(f"{f}[{a}:{a + w}]" for f, a, w in self.fields()) + ")"
