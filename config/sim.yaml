# The embedded default: the Langley stand (langley.yaml) with the simulated plant in place of
# hardware. No CAN hardware, no root, no kernel CAN module: python-can's in-process `virtual` bus.
base: langley.yaml
stand_id: langley-sim

can:
  interface: virtual
  channel: airspring-sim

daemon:
  mavlink:
    address: "127.0.0.1:14560"
    system_id: 1
    component_id: 1
    # Unsigned for the embedded default. To require signed commands, write 32 random bytes to a
    # file readable only by you (head -c 32 /dev/urandom > ~/.airspring.key; chmod 600 it) and
    # name it here; airspringctl reads the same key from this config.
    signing_key: null
    telemetry_rate: "10 Hz"
  record:
    directory: ./runs
    rotate_size: "256 MiB"
    rotate_interval: "1 hour"
    flush_interval: "0.25 s"              # a crash loses at most this + one write (< 0.5 s)
  realtime:
    priority: 50                    # SCHED_FIFO for the loop process where permitted (root or
                                    # CAP_SYS_NICE); elsewhere it runs at normal priority and
                                    # says so (require: none), so no root is needed
    cpus: all
    lock_memory: false
    require: none
  log_level: info

sim:
  initial_weight: "41500 lb"        # the figure-10 test weight
  start: at_height                  # at_height | on_stops
  max_step: "1 ms"                  # largest plant integration sub-step (see sim_plant.model)
  seed: 1
