"""The plant of a scenario as an FMI 3.0 co-simulation slave (pythonfmu3): `boomsim.fmi.slave`'s model in
pythonfmu3's slave class. See `boomsim.fmi.slave` for what it does; here only what FMI 3.0 does differently:

- the independent variable `time` [s] comes first (FMI 3.0 requires one), so the inputs start at value
  reference 1;
- reals are Float64 and the seed an Int64 (its whole declared range), each variable's unit and range on
  its own element;
- pythonfmu3 (0.3) passes neither the start nor the stop time of fmi3EnterInitializationMode on: the run
  lasts the scenario's `run.duration` (set it when exporting, `--set run.duration=...`), and a first doStep
  from a time other than 0 fails.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element

from pythonfmu3 import (DefaultExperiment, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult, Fmi3Variability,
                        Float64, Int64)

from boomsim.fmi.slave import PlantCore


class PlantSlave3(PlantCore, Fmi3Slave):
    """The FMU's model class; the exported script subclasses it under the FMU's model name."""

    REAL, INTEGER, CAUSALITY, VARIABILITY, STATUS = Float64, Int64, Fmi3Causality, Fmi3Variability, Fmi3Status
    REAL_TAG = "Float64"
    VR0 = 1
    GET_NAME, SET_NAME = "getFloat64", "setFloat64"
    DEFAULT_EXPERIMENT = DefaultExperiment

    def _register_first(self) -> None:
        self._add(Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                          description="simulated time", getter=self._time), "s")

    @staticmethod
    def _typed(sv: Element) -> Element:
        return sv

    #: doStep's results, made once: pythonfmu3 reads `status` and `terminateSimulation` from what do_step
    #: returns, and on a bool both lookups fail, raising and clearing an AttributeError each (measured: 30.7
    #: against 24.2 us for FMI 2.0's step)
    _OK = Fmi3StepResult(status=Fmi3Status.ok)
    _DISCARD = Fmi3StepResult(status=Fmi3Status.discard)

    def do_step(self, current_time, step_size):
        return self._OK if PlantCore.do_step(self, current_time, step_size) else self._DISCARD

    def set_float64(self, vrs, values):
        self._set(vrs, values, Fmi3Slave.set_float64)

    def get_float64(self, vrs):
        return self._get(vrs, Fmi3Slave.get_float64)
