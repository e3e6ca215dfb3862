"""Fast construction of the frozen value types built every cycle.

A ``@dataclass(frozen=True, slots=True)`` stores each field in its generated ``__init__`` with
``object.__setattr__(self, name, value)``: a slot-wrapper call through the generic attribute
machinery, 20–45× slower per field than a plain attribute store (measured: 30 fields,
29–45 µs against 0.64 µs on the shared project machine). The cycle builds eight such values per
period (measurements, outputs, controller state, input and output, plant inputs and state, the
report: 125 fields), and under callgrind their ``__init__`` calls were 28 % of all the
instructions of a lockstep run.

:func:`fast_frozen_init` replaces that ``__init__`` with one of the same signature (the same
parameters, order, defaults and keyword-only markers) that, for the duration of the call, gives
the new instance a private mutable twin of its class — a subclass that adds no slots, so the
layout is the same, and whose ``__setattr__`` is ``object``'s — stores the fields with plain
attribute stores, and gives the instance its class back. Two slow calls instead of one per
field. Nothing else changes: the instance is of the frozen class, assigning or deleting a
field still raises ``FrozenInstanceError``, and equality, hashing, ``repr``, pickling,
``dataclasses.replace`` and ``fields`` are the dataclass's own. No other code ever sees the
twin (the instance is not yet returned while it has it).

Only what these value types use is supported; anything else (``__post_init__``, ``InitVar``,
``init=False`` fields, a class that is not a frozen slots dataclass) is refused at import.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_MISSING = dataclasses.MISSING


def fast_frozen_init(cls: type[T]) -> type[T]:
    """Decorate (outside ``@dataclass(frozen=True, slots=True)``): the same class, with the
    fast ``__init__`` described in the module docstring. The dataclass's own ``__init__`` is
    kept as ``cls.__dataclass_init__`` (the tests compare the two)."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__}: fast_frozen_init needs a frozen slots dataclass")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: __post_init__ is not supported")
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if any(not f.init for f in fields) or len(fields) != len(cls.__dataclass_fields__):  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__name__}: init=False fields and InitVar are not supported")
    twin = type(
        f"_Mutable{cls.__name__}",
        (cls,),
        {"__slots__": (), "__setattr__": object.__setattr__, "__delattr__": object.__delattr__},
    )
    ns: dict[str, Any] = {"_set": object.__setattr__, "_twin": twin, "_cls": cls}
    positional: list[str] = []
    keyword: list[str] = []
    body: list[str] = []
    for f in fields:
        name = f.name
        if f.default is not _MISSING:
            ns[f"_dflt_{name}"] = f.default
            param = f"{name}=_dflt_{name}"
        elif f.default_factory is not _MISSING:
            ns[f"_fact_{name}"] = f.default_factory
            param = f"{name}=_MISSING"
            body.append(f"    if {name} is _MISSING:\n        {name} = _fact_{name}()\n")
        else:
            param = name
        (keyword if f.kw_only else positional).append(param)
    ns["_MISSING"] = _MISSING
    sig = ", ".join(["self", *positional, *(["*", *keyword] if keyword else [])])
    stores = "".join(f"    self.{f.name} = {f.name}\n" for f in fields)
    src = (
        f"def __init__({sig}):\n"
        + "".join(body)
        + "    _set(self, '__class__', _twin)\n"
        + stores
        + "    _set(self, '__class__', _cls)\n"
    )
    exec(src, ns)  # as dataclasses itself builds __init__
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    cls.__dataclass_init__ = cls.__init__  # type: ignore[attr-defined]
    setattr(cls, "__init__", init)  # noqa: B010 (mypy: no method assignment)
    return cls
