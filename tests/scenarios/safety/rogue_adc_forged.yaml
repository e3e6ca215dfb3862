description: "Issue case 4: a rogue sender forges ADC frames (correct CRC, own alive counter) claiming the vehicle low for 3 s: alive-counter anomalies trip bus_integrity within 0.5 s"
config: ../../../config/sim.yaml
io: can
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: rogue_adc, value: "-0.3 in"}
  - {at: "5 s", do: clear_fault, name: rogue_adc}
expect: {trip: bus_integrity, stimulus: "2 s", within: "0.5 s", action: vent, final_state: fault}
