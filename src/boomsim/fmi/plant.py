"""The plant of a scenario as an FMI 2.0 co-simulation slave (pythonfmu): `boomsim.fmi.slave`'s model in
pythonfmu's slave class. See `boomsim.fmi.slave` for what it does; here only what FMI 2.0 names differently.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from boomsim.fmi.slave import SPEC_FILE, PlantCore, keep_alive  # noqa: F401  (exported FMUs' scripts import them here)


class PlantSlave(PlantCore, Fmi2Slave):
    """The FMU's model class; the exported script subclasses it under the FMU's model name."""

    REAL, INTEGER, CAUSALITY, VARIABILITY, STATUS = Real, Integer, Fmi2Causality, Fmi2Variability, Fmi2Status
    DEFAULT_EXPERIMENT = DefaultExperiment

    def to_xml(self, model_options=dict()) -> Element:
        """With the initial unknowns: the outputs are calculated at initialization too (FMI 2.0 sec. 2.2.8)."""
        root = super().to_xml(model_options)
        structure = root.find("ModelStructure")
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in structure.find("Outputs"):
            SubElement(initial, "Unknown", index=unknown.get("index"))
        return root

    def set_real(self, vrs, values):
        self._set(vrs, values, Fmi2Slave.set_real)

    def get_real(self, vrs):
        return self._get(vrs, Fmi2Slave.get_real)

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._setup(start_time, stop_time)
