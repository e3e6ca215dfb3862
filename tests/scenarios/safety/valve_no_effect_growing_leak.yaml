description: "A leak that grows 5 % every 1.25 s from 2e-4 in^2/s (1.3 K_N) at 41,500 lb, armed in type 1: the loop makes it up (the leak warning at first), the valve opens further, and once the unexplained outflow is 70 % of a commanded inflow above 3x the bleed flow for 1 s, valve_no_effect vents while the loop still holds (valve ~75 % open). Until this scenario no closed-loop test tripped valve_no_effect: its predicate applied K_N twice to the leak estimate and could never be true; a leak grown to 27 K_N then saturated the valve and the vehicle fell to travel_limit"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "60 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: leak, value: "0.0002 in^2/s"}
  - {at: "3.25 s", do: fault, name: leak, value: "0.00021 in^2/s"}
  - {at: "4.5 s", do: fault, name: leak, value: "0.000221 in^2/s"}
  - {at: "5.75 s", do: fault, name: leak, value: "0.000232 in^2/s"}
  - {at: "7 s", do: fault, name: leak, value: "0.000243 in^2/s"}
  - {at: "8.25 s", do: fault, name: leak, value: "0.000255 in^2/s"}
  - {at: "9.5 s", do: fault, name: leak, value: "0.000268 in^2/s"}
  - {at: "10.75 s", do: fault, name: leak, value: "0.000281 in^2/s"}
  - {at: "12 s", do: fault, name: leak, value: "0.000295 in^2/s"}
  - {at: "13.25 s", do: fault, name: leak, value: "0.00031 in^2/s"}
  - {at: "14.5 s", do: fault, name: leak, value: "0.000326 in^2/s"}
  - {at: "15.75 s", do: fault, name: leak, value: "0.000342 in^2/s"}
  - {at: "17 s", do: fault, name: leak, value: "0.000359 in^2/s"}
  - {at: "18.25 s", do: fault, name: leak, value: "0.000377 in^2/s"}
  - {at: "19.5 s", do: fault, name: leak, value: "0.000396 in^2/s"}
  - {at: "20.75 s", do: fault, name: leak, value: "0.000416 in^2/s"}
  - {at: "22 s", do: fault, name: leak, value: "0.000437 in^2/s"}
  - {at: "23.25 s", do: fault, name: leak, value: "0.000458 in^2/s"}
  - {at: "24.5 s", do: fault, name: leak, value: "0.000481 in^2/s"}
  - {at: "25.75 s", do: fault, name: leak, value: "0.000505 in^2/s"}
  - {at: "27 s", do: fault, name: leak, value: "0.000531 in^2/s"}
  - {at: "28.25 s", do: fault, name: leak, value: "0.000557 in^2/s"}
  - {at: "29.5 s", do: fault, name: leak, value: "0.000585 in^2/s"}
  - {at: "30.75 s", do: fault, name: leak, value: "0.000614 in^2/s"}
  - {at: "32 s", do: fault, name: leak, value: "0.000645 in^2/s"}
  - {at: "33.25 s", do: fault, name: leak, value: "0.000677 in^2/s"}
  - {at: "34.5 s", do: fault, name: leak, value: "0.000711 in^2/s"}
  - {at: "35.75 s", do: fault, name: leak, value: "0.000747 in^2/s"}
  - {at: "37 s", do: fault, name: leak, value: "0.000784 in^2/s"}
  - {at: "38.25 s", do: fault, name: leak, value: "0.000823 in^2/s"}
  - {at: "39.5 s", do: fault, name: leak, value: "0.000864 in^2/s"}
  - {at: "40.75 s", do: fault, name: leak, value: "0.000908 in^2/s"}
  - {at: "42 s", do: fault, name: leak, value: "0.000953 in^2/s"}
  - {at: "43.25 s", do: fault, name: leak, value: "0.001 in^2/s"}
  - {at: "44.5 s", do: fault, name: leak, value: "0.00105 in^2/s"}
  - {at: "45.75 s", do: fault, name: leak, value: "0.0011 in^2/s"}
  - {at: "47 s", do: fault, name: leak, value: "0.00116 in^2/s"}
  - {at: "48.25 s", do: fault, name: leak, value: "0.00122 in^2/s"}
  - {at: "49.5 s", do: fault, name: leak, value: "0.00128 in^2/s"}
  - {at: "50.75 s", do: fault, name: leak, value: "0.00134 in^2/s"}
expect: {trip: valve_no_effect, action: vent, final_state: fault, trips_include: [leak], true_height_min: "-0.53 in"}
