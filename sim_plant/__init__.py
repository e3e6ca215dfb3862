"""The simulated stand: the nonlinear plant model (:mod:`sim_plant.model`)."""

from sim_plant.model import (
    PlantInputs,
    PlantParams,
    PlantState,
    Sensors,
    balancing_valve_opening,
    bleed_flow_kg_s,
    default_inputs,
    initial_state,
    measure,
    plant_params_from_config,
    relief_flow_kg_s,
    spring_force_n,
    step,
    valve_flow_kg_s,
    valve_opening_for_flow,
)

__all__ = [
    "PlantInputs",
    "PlantParams",
    "PlantState",
    "Sensors",
    "balancing_valve_opening",
    "bleed_flow_kg_s",
    "default_inputs",
    "initial_state",
    "measure",
    "plant_params_from_config",
    "relief_flow_kg_s",
    "spring_force_n",
    "step",
    "valve_flow_kg_s",
    "valve_opening_for_flow",
]
