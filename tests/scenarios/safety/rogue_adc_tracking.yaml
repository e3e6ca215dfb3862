description: "Issue 10 case 4, the careful forger: a rogue sends ADC frames with correct CRC and the real node's alive counter + 1, claiming the vehicle low for 3 s; each real frame then repeats, and the repeats trip bus_integrity within 0.5 s (they used to cancel against their own rejection)"
config: ../../../config/sim.yaml
io: can
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: rogue_adc_tracking, value: "-0.3 in"}
  - {at: "5 s", do: clear_fault, name: rogue_adc_tracking}
expect: {trip: bus_integrity, stimulus: "2 s", within: "0.5 s", action: vent, final_state: fault}
