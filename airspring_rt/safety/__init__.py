"""The stand's safety logic, in the core: estimators and the gas observer (how the stand knows
a signal lies), the interlock table (one row per detection, pre-arm rule included), its
evaluation, the reactions shaped by the situation, and the design checks. ``docs/SAFETY.md``
is generated from here (:mod:`airspring_rt.safety.docs`)."""
