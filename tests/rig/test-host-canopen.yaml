# config/sim-canopen.yaml as the real-time daemon tests run it on a shared CI host: the same
# allowance as tests/rig/test-host.yaml (a 1 s gap and 90 % late cycles; the stand keeps its
# limits, loop_overrun is tested in lockstep), on the CANopen node table.
base: ../../config/sim-canopen.yaml
safety:
  stall: "1 s"
  overrun_fraction: 0.9
