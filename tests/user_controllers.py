"""Users' controllers that go wrong, for the tests of what boomsim does then (tests/test_robustness.py,
tests/test_sweep.py): referenced as "user_controllers:Class" (pytest puts tests/ on the import path)."""

import math


class _Base:
    name = "user"
    telemetry_names = ()
    uses_task = True                 # they run on the paper scenario, which has a [task] table

    def __init__(self, params, info):
        pass

    def reset(self, info):
        pass

    def telemetry(self, out):
        pass


class Raising(_Base):
    """Raises inside step() from t = 0.2 s on."""

    name = "raising"

    def step(self, t, sensors, volts):
        if t >= 0.2:
            raise RuntimeError("valve driver fault")
        volts[:] = 0.0


class NanVolts(_Base):
    """Commands NaN on the boom's valve 4 from t = 0.1 s on."""

    name = "nan-volts"

    def step(self, t, sensors, volts):
        volts[:] = 0.0
        if t >= 0.1:
            volts[1, 3] = math.nan


class BadInit(_Base):
    """Cannot be built."""

    def __init__(self, params, info):
        raise ValueError("no calibration file")


class Exiting(_Base):
    """Calls sys.exit(0) inside step() from t = 0.2 s on."""

    name = "exiting"

    def step(self, t, sensors, volts):
        import sys
        if t >= 0.2:
            sys.exit(0)
        volts[:] = 0.0


class Interrupting(_Base):
    """Raises KeyboardInterrupt itself inside step() from t = 0.2 s on (no user pressed anything)."""

    name = "interrupting"

    def step(self, t, sensors, volts):
        if t >= 0.2:
            raise KeyboardInterrupt
        volts[:] = 0.0
