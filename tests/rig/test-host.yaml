# The embedded default (config/sim.yaml) as the real-time daemon tests run it on a shared CI host.
# Such a host stalls the whole VM for ~100 ms now and then (FACTS.md, docs/PERFORMANCE.md), even
# with the loop at SCHED_FIFO; at the stand's own loop_overrun limits (one 100 ms gap vents) a
# test that needs the stand armed or disarmed for tens of seconds then fails on the host, not on
# the code. These tests are about the operator's commands, recording and signals, so they allow
# a 1 s gap and 90 % late cycles; loop_overrun itself is tested in lockstep and by
# tests/test_interlocks.py, and the stand keeps its limits.
base: ../../config/sim.yaml
safety:
  stall: "1 s"
  overrun_fraction: 0.9
