"""The one interface every boomsim controller implements.

A controller sees what a rig's computer sees: a `PlantInfo` (names, sampling period and the *nominal* parameter
set it was designed with, never the plant's true values) at reset, then a `SensorReadings` record at every
sample. It answers with cartridge command voltages, written in place into an (N, 5) array (valve 1..5 of
each cylinder's programmable valve), which the plant holds until the next sample.

    class MyController:
        name = "mine"
        telemetry_names = ("boom.q_ref_rad",)            # optional signals for the recording
        def reset(self, info: PlantInfo) -> None: ...
        def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None: ...
        def telemetry(self, out: np.ndarray) -> None: ...  # fill len(telemetry_names) values

A scenario names a controller from `controllers.REGISTRY` or by import path (`"mypackage.module:MyController"`);
it is built as `Cls(params, info)` with the scenario's `[control.<name>]` table as `params`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class PlantInfo:
    """What a controller may know about the plant it drives.

    cylinders/joints: names in actuation order; control_dt: sampling period [s]; nominal: the nominal
    `HydraulicParams` (the model's parameter file, without a scenario's deviations); urdf: the nominal
    kinematics; payload_nominal: the payload [kg] the controller is told about (0 unless a scenario says).
    """

    cylinders: tuple[str, ...]
    joints: tuple[str, ...]
    control_dt: float
    nominal: Any
    urdf: Path | None
    command_max: np.ndarray           # (N, 5) V


class SensorReadings:
    """Readings at one sample (arrays reused between samples; copy what you keep).

    t [s]; q (N,) joint encoder angles [rad] (bench: position [m]); p_head, p_rod (N,) chamber pressures [Pa],
    p_supply [Pa] supply pressure transducer. All absolute pressures, with the scenario's noise and quantisation.
    """

    __slots__ = ("t", "q", "p_head", "p_rod", "p_supply")

    def __init__(self, n: int):
        self.t = 0.0
        self.q = np.zeros(n)
        self.p_head = np.zeros(n)
        self.p_rod = np.zeros(n)
        self.p_supply = 0.0


class Controller(Protocol):
    name: str
    telemetry_names: tuple[str, ...]

    def reset(self, info: PlantInfo) -> None: ...

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None: ...

    def telemetry(self, out: np.ndarray) -> None: ...
