"""C fast path of :func:`sim_plant.model.step_chunks` and :func:`sim_plant.model.adc_boxcar`
(sim_plant/_fastplant.c). Each returns ``None`` when the Python code must run instead (it
then changed nothing)."""

from collections.abc import Sequence

from sim_plant.model import PlantInputs, PlantParams, PlantState

#: sha256 of the _fastplant.c it was built from ("" if built without setup.py's macro)
SOURCE_SHA256: str

def step_chunks(
    state: PlantState,
    inputs: PlantInputs,
    chunk_s: float,
    n_chunks: int,
    params: PlantParams,
    forces: Sequence[float] | None,
    heights: list[float] | None,
    pressures: list[float] | None,
    /,
) -> PlantState | None: ...
def adc_boxcar(
    params: PlantParams,
    heights: Sequence[float],
    pressures_abs: Sequence[float],
    supply_gauge_pa: float,
    normals: Sequence[float] | None,
    start: int,
    /,
) -> tuple[float, float, float] | None: ...
def configure(plant_state_cls: type[PlantState], /) -> None: ...
def stats() -> dict[str, dict[str, int]]: ...
def reset_stats() -> None: ...
