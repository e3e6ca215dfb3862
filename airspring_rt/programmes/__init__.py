"""Commissioning programmes: the paper's TESTS run on the cycle's reports (pure; see
:mod:`airspring_rt.programmes.base`) and the fits that turn their records into calibrated
constants (:mod:`airspring_rt.programmes.fits`)."""

from airspring_rt.programmes.base import Programme, Trace
from airspring_rt.programmes.runner import ProgrammeRunner
from airspring_rt.programmes.stand_tests import (
    AreaSlope,
    BleedNozzle,
    EffectiveArea,
    EffectiveAreaDrain,
    SealedBounce,
    StepResponse,
    ValveGain,
)

__all__ = [
    "AreaSlope",
    "BleedNozzle",
    "EffectiveArea",
    "EffectiveAreaDrain",
    "Programme",
    "ProgrammeRunner",
    "SealedBounce",
    "StepResponse",
    "Trace",
    "ValveGain",
]
