description: "Arming refused with every reason named: E-stop pressed, zone breached with 100,000 lb on the stops, a silent node, supply low"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "100000 lb", start: on_stops}
duration: "4 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: input, name: personnel_zone, value: breached}
  - {at: "0.5 s", do: arm}        # refused: zone not clear, the vehicle needs > 20 psig
  - {at: "1 s", do: input, name: estop, value: pressed}
  - {at: "1 s", do: fault, name: adc_node_silent}
  - {at: "0 s", do: supply, pressure: "150 psig"}
  - {at: "2 s", do: arm}          # refused, every reason
  - {at: "2.5 s", do: input, name: estop, value: released}
  - {at: "2.5 s", do: input, name: personnel_zone, value: clear}
  - {at: "2.5 s", do: clear_fault, name: adc_node_silent}
  - {at: "2.5 s", do: supply, pressure: "300 psig"}
  - {at: "3 s", do: reset}
  - {at: "3.5 s", do: arm}        # accepted
expect: {final_state: armed}
