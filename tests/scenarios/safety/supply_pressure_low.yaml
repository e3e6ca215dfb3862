description: "Supply falls to 150 psig: hold (spring sealed); a reset is refused while sealed; disarm vents, then reset"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: supply, pressure: "150 psig"}
  - {at: "5 s", do: reset}      # refused: sealed (hold)
  - {at: "6 s", do: disarm}     # vents; stays latched
  - {at: "7 s", do: reset}      # accepted: disarmed
  - {at: "8 s", do: arm}        # refused: supply still low
expect: {trip: supply_pressure_low, stimulus: "3 s", within: "0.208 s", action: hold, latched_until: "6 s", final_state: disarmed}
