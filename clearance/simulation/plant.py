"""The plant: actuator, aircraft, envelope, sensor and the detector's LPV model, loaded as one."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

from clearance.config import (
    build_record,
    check_keys,
    default_config_path,
    load_toml,
    loads_toml,
    read_text,
)
from clearance.errors import ConfigError
from clearance.fdd.lpv import LpvCoefficients, load_lpv
from clearance.models.actuator import ActuatorParams, load_actuator
from clearance.models.aircraft import AircraftParams, EnvelopeParams, load_aircraft, load_envelope


class SensorParams(NamedTuple):
    """Rod-position sensor: y = quantise(x + n), n ~ N(0, σ²)."""

    rod_noise_std_mm: float
    rod_quantization_mm: float = 0.0

    BOUNDS = {"rod_noise_std_mm": (0.0, 5.0), "rod_quantization_mm": (0.0, 1.0)}


def load_sensor(path: str | Path | None = None) -> SensorParams:
    """Read ``[sensor]`` from a TOML file (default: the shipped configs/sensor.toml)."""
    path = Path(path) if path is not None else default_config_path("sensor.toml")
    data = load_toml(path)
    check_keys(data, ["sensor"], required=["sensor"], source=str(path))
    return build_record(SensorParams, data["sensor"], source=str(path), prefix="sensor.")


PLANT_PARTS = ("actuator", "aircraft", "envelope", "sensor", "lpv")


@dataclasses.dataclass(frozen=True)
class Plant:
    """Everything the simulator needs besides the FDD tuning; ``texts`` keeps the file texts
    (stored with results for provenance)."""

    actuator: ActuatorParams
    aircraft: AircraftParams
    envelope: EnvelopeParams
    sensor: SensorParams
    lpv: LpvCoefficients
    source: str = "<defaults>"
    texts: tuple[tuple[str, str], ...] = ()


def load_plant(path: str | Path | None = None) -> Plant:
    """Load a plant description (``[plant]`` table naming the part files, relative paths)."""
    path = Path(path) if path is not None else default_config_path("plant.toml")
    plant_text = read_text(path)
    data = loads_toml(plant_text, str(path))
    check_keys(data, ["plant"], required=["plant"], source=str(path))
    table = data["plant"]
    check_keys(table, PLANT_PARTS, required=PLANT_PARTS, source=str(path), prefix="plant.")
    for k in PLANT_PARTS:
        if not isinstance(table[k], str) or not table[k]:
            raise ConfigError(f"expected a file name, got {table[k]!r}", source=str(path),
                              key=f"plant.{k}")
    files = {k: (path.parent / table[k]) for k in PLANT_PARTS}
    # each part text is read once, through read_text (a directory, a missing file or bytes that
    # are not UTF-8 are one-line errors); the loaders below read the same files
    texts = tuple((k, read_text(files[k])) for k in PLANT_PARTS)
    return Plant(
        actuator=load_actuator(files["actuator"]),
        aircraft=load_aircraft(files["aircraft"]),
        envelope=load_envelope(files["envelope"]),
        sensor=load_sensor(files["sensor"]),
        lpv=load_lpv(files["lpv"]),
        source=str(path),
        texts=(("plant", plant_text),) + texts,
    )
