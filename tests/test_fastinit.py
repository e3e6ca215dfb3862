"""airspring_rt.fastinit: the fast __init__ of the per-cycle frozen values builds exactly what the
dataclass's own __init__ builds, and the values stay frozen."""

from __future__ import annotations

import dataclasses
import inspect
import math
import pickle

import pytest

from airspring_rt import control as ctl
from airspring_rt.cycle import CycleReport, Mode, State
from airspring_rt.fastinit import fast_frozen_init
from airspring_rt.io import Measurements, Outputs
from sim_plant import model as pm

FAST = (
    Measurements,
    Outputs,
    CycleReport,
    ctl.ControllerState,
    ctl.ControlInput,
    ctl.ControlOutput,
    pm.PlantState,
    pm.PlantInputs,
)


def _sample_args(cls: type) -> dict[str, object]:
    """A distinct value for every field, of a type the field accepts."""
    out: dict[str, object] = {}
    for k, f in enumerate(dataclasses.fields(cls)):
        t = str(f.type)
        if f.name in ("state",):
            out[f.name] = State.ARMED
        elif f.name == "mode":
            out[f.name] = Mode.TYPE1 if cls is CycleReport else "type1"
        elif t == "bool":
            out[f.name] = k % 2 == 0
        elif t == "int":
            out[f.name] = 1000 + k
        elif "tuple" in t:
            out[f.name] = (f"x{k}",)
        elif "None" in t:
            out[f.name] = None
        else:
            out[f.name] = 0.5 + k
    return out


@pytest.mark.parametrize("cls", FAST, ids=lambda c: c.__name__)
def test_the_fast_init_builds_what_the_dataclass_init_builds(cls: type) -> None:
    args = _sample_args(cls)
    ref = object.__new__(cls)
    cls.__dataclass_init__(ref, **args)  # type: ignore[attr-defined]
    fast = cls(**args)
    assert type(fast) is cls
    assert fast == ref and hash(fast) == hash(ref) and repr(fast) == repr(ref)
    for f in dataclasses.fields(cls):
        assert getattr(fast, f.name) is getattr(ref, f.name)
    # positionally, too
    assert cls(*args.values()) == ref
    # the same signature (parameters, order, defaults, keyword-only markers)
    sig_fast = inspect.signature(cls.__init__)
    sig_ref = inspect.signature(cls.__dataclass_init__)  # type: ignore[attr-defined]
    assert [(p.name, p.kind, p.default) for p in sig_fast.parameters.values()] == [
        (p.name, p.kind, p.default) for p in sig_ref.parameters.values()
    ]


@pytest.mark.parametrize("cls", FAST, ids=lambda c: c.__name__)
def test_the_values_stay_frozen(cls: type) -> None:
    v = cls(**_sample_args(cls))
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(v, name, 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        delattr(v, name)
    back = pickle.loads(pickle.dumps(v))
    assert back == v and type(back) is cls
    assert type(dataclasses.replace(v)) is cls and dataclasses.replace(v) == v


def test_defaults_are_the_dataclass_defaults() -> None:
    assert Outputs() == Outputs(0.0, False, False, False, False, False)
    r = ctl.ControlInput(1.0, 2.0, 3.0, 4.0)
    assert math.isnan(r.center_v) and math.isnan(r.gas_temperature_k) and not r.damping


def test_a_missing_argument_is_a_type_error() -> None:
    with pytest.raises(TypeError):
        ctl.ControlOutput(0.0)  # type: ignore[call-arg]


def test_unsupported_classes_are_refused() -> None:
    @dataclasses.dataclass(slots=True)
    class NotFrozen:
        x: int

    with pytest.raises(TypeError, match="frozen slots"):
        fast_frozen_init(NotFrozen)

    @dataclasses.dataclass(frozen=True, slots=True)
    class WithPost:
        x: int

        def __post_init__(self) -> None:
            pass

    with pytest.raises(TypeError, match="__post_init__"):
        fast_frozen_init(WithPost)

    @dataclasses.dataclass(frozen=True, slots=True)
    class NoInit:
        x: int
        y: int = dataclasses.field(init=False, default=0)

    with pytest.raises(TypeError, match="init=False"):
        fast_frozen_init(NoInit)


def test_keyword_only_fields_and_factories() -> None:
    @fast_frozen_init
    @dataclasses.dataclass(frozen=True, slots=True)
    class K:
        a: int
        b: list[int] = dataclasses.field(default_factory=list)
        c: int = dataclasses.field(default=3, kw_only=True)

    k = K(1)
    assert (k.a, k.b, k.c) == (1, [], 3) and K(1).b is not k.b
    assert K(1, [2], c=4) == K(a=1, b=[2], c=4)
    with pytest.raises(TypeError):
        K(1, [2], 4)  # type: ignore[misc]
