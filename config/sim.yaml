# The embedded default: the Langley stand (langley.yaml) with the simulated plant in place of
# hardware. No CAN hardware, no root, no kernel CAN module: python-can's in-process `virtual` bus.
base: langley.yaml
stand_id: langley-sim

can:
  interface: virtual
  channel: airspring-sim

sim:
  initial_weight: "41500 lb"        # the figure-10 test weight
  start: at_height                  # at_height | on_stops
  max_step: "1 ms"                  # largest plant integration sub-step (see sim_plant.model)
  seed: 1
