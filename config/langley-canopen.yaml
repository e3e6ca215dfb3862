# The Langley stand built from catalogue CANopen modules instead of the project's own nodes
# (README, "A stand from catalogue parts"; docs/CAN.md, "CANopen"). Everything but the bus is
# langley.yaml. The node table says which module carries which signal; the I/O port is built
# from it, and the controller writes and reads back every device setting the stand's safety
# relies on before a node is started (a mismatch refuses arming, naming object and values).
#
# Three modules, each described by its EDS (config/airspring-*.eds are the project's stand-ins
# for the vendors' own EDS files; on a real stand name the vendor's file instead):
#   analog_in  CiA 401 4-channel analogue input module: potentiometer wiper (24-bit channel),
#              the two pressure transducers (4-20 mA, 16-bit), the potentiometer's supply
#   positioner CiA 401 module at the valve: analogue output to the positioner (4-20 mA),
#              stem position back (analogue input), enable (digital output), the positioner's
#              alarm contacts (digital inputs)
#   discrete   CiA 401 8-in / 8-out digital module: bleed solenoid, exciter enable, beacon,
#              supply isolation valve; E-stop chain, personnel zone, relief switch, pressure
#              switch and the feedback contacts
base: langley.yaml

can:
  protocol: canopen
  canopen:
    controller_node_id: 1
    heartbeat_period: "100 ms"      # the controller's own heartbeat
    consumer_time: "300 ms"         # 0x1016 on each module: no controller heartbeat -> error values
    communication_error: pre_operational   # 0x1029:1
    sdo_timeout: "100 ms"
    nodes:
      analog_in:
        node_id: 2
        eds: airspring-ai.eds
        heartbeat_period: "100 ms"  # 0x1017
        heartbeat_timeout: "300 ms" # the controller's consumer time of this node
        pdo_timeout: "20 ms"        # 5 SYNC periods
        rpdo_deadline: "0 ms"       # no outputs
        inputs:
          height_v:                 {object: "0x6402:1", raw_min: 0, raw_max: 16777215, min: "0 V", max: "100 V"}
          spring_pressure_gauge_pa: {object: "0x6401:2", raw_min: 0, raw_max: 32767, min: "0 psig", max: "300 psig"}
          supply_pressure_gauge_pa: {object: "0x6401:3", raw_min: 0, raw_max: 32767, min: "0 psig", max: "500 psig"}
          pot_supply_v:             {object: "0x6401:4", raw_min: 0, raw_max: 30000, min: "0 V", max: "120 V"}
        emcy:
          "0x5000": {fault: adc}                      # ADC self-test
          "0xFF01": {fault: height_sensor}            # channel 1: open wire or at a rail
          "0xFF02": {fault: spring_pressure_sensor}   # channel 2: loop open or out of range
          "0xFF03": {fault: supply_pressure_sensor}   # channel 3
          "0xFF04": {fault: pot_supply}               # channel 4: excitation out of tolerance
      positioner:
        node_id: 3
        eds: airspring-ao.eds
        heartbeat_period: "100 ms"
        heartbeat_timeout: "300 ms"
        pdo_timeout: "20 ms"
        rpdo_deadline: "20 ms"      # no command for 5 periods: the valve closes (error value)
        inputs:
          valve_position:  {object: "0x6401:1", raw_min: 0, raw_max: 32767, min: 0, max: 1}
          valve_stuck:     {object: "0x6000:1", bit: 0}   # positioner deviation alarm contact
          valve_no_supply: {object: "0x6000:1", bit: 1}   # instrument-air pressure switch
          valve_overtemp:  {object: "0x6000:1", bit: 2}   # positioner fault contact
        outputs:
          valve_opening: {object: "0x6411:1", raw_min: 0, raw_max: 32767, min: 0, max: 1, error_value: 0}
          valve_enable:  {object: "0x6200:1", bit: 0, error_value: false}
        emcy:
          "0x5000": {fault: node}
      discrete:
        node_id: 4
        eds: airspring-dio.eds
        heartbeat_period: "100 ms"
        heartbeat_timeout: "300 ms"
        pdo_timeout: "20 ms"
        rpdo_deadline: "20 ms"
        inputs:
          estop_ok:              {object: "0x6000:1", bit: 0}
          zone_clear:            {object: "0x6000:1", bit: 1}
          relief_open:           {object: "0x6000:1", bit: 2}
          pressure_switch_high:  {object: "0x6000:1", bit: 3}
          bleed_closed:          {object: "0x6000:1", bit: 4}
          exciter_on:            {object: "0x6000:1", bit: 5}
          supply_isolation_open: {object: "0x6000:1", bit: 6}
        outputs:
          bleed_energised:       {object: "0x6200:1", bit: 0, error_value: false}  # bleed opens
          exciter_enable:        {object: "0x6200:1", bit: 1, error_value: false}
          beacon:                {object: "0x6200:1", bit: 2, error_value: true}   # lit on a fault
          supply_isolation_open: {object: "0x6200:1", bit: 3, error_value: false}  # closes
        emcy:
          "0x5000": {fault: node}
          "0x2310": {fault: node}   # output overcurrent
