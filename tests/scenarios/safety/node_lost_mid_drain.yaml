description: "Lose the valve node mid-drain (80,000 -> 20,000 lb at 670 lb/s): its watchdog closes the valve, node_lost vents"
config: ../../../config/sim.yaml
set:
  bleed.nozzle_coefficient: "2.68e-4 in^2/s"   # (A1) x 1.25, as drain.yaml
io: direct
plant: {weight: "80000 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "20000 lb"}
  - {at: "30 s", do: fault, name: valve_node_silent}
  - {at: "35 s", do: reset}     # refused: the node is still silent
expect: {trip: node_lost, stimulus: "30 s", within: "0.108 s", action: vent, final_state: fault}
