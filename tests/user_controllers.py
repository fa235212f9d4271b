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

    def step(self, t, sensors, volts):
        volts[:] = 0.0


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


class OsExiting(_Base):
    """Calls os._exit(3) inside step() from t = 0.2 s on (ends the process, unless boomsim holds it)."""

    name = "os-exiting"

    def step(self, t, sensors, volts):
        import os
        if t >= 0.2:
            os._exit(3)
        volts[:] = 0.0


class Killing(_Base):
    """Kills its own process with SIGKILL inside step() from t = 0.2 s on (nothing can catch it)."""

    name = "killing"

    def step(self, t, sensors, volts):
        import os
        import signal
        if t >= 0.2:
            os.kill(os.getpid(), signal.SIGKILL)
        volts[:] = 0.0


class Sleeping(_Base):
    """Blocks in step() from t = 0.2 s on: sleeps for a day (a Python-level hang)."""

    name = "sleeping"

    def step(self, t, sensors, volts):
        import time
        if t >= 0.2:
            time.sleep(86400)
        volts[:] = 0.0


class Spinning(_Base):
    """Spins in compiled code from t = 0.2 s on, where Python's signal handlers never run (a C-level hang)."""

    name = "spinning"

    def __init__(self, params, info):
        from numba import njit   # compiled: Python's handlers never run inside it (a blocking sleep lets them)

        @njit(cache=False)
        def spin(x):
            while x > 0:
                x = (x * 1103515245 + 12345) % 2147483647 + 1
            return x

        spin(-1)                 # compiled here, not in step()
        self.spin = spin

    def step(self, t, sensors, volts):
        if t >= 0.2:
            self.spin(1)
        volts[:] = 0.0


class NoReset:
    """Has step() but no reset(): refused before the run."""

    uses_task = True

    def __init__(self, params, info):
        pass

    def step(self, t, sensors, volts):
        volts[:] = 0.0


class NoneKernel(_Base):
    """Declares kernel = None (a compiled controller without its kernel)."""

    kernel = None
    kernel_state = None
    kernel_params = None

    def step(self, t, sensors, volts):
        volts[:] = 0.0


class DuplicateTelemetry(_Base):
    """Names one telemetry signal twice (two columns of one name: an unreadable signals table)."""

    telemetry_names = ("boom.x", "boom.x")

    def step(self, t, sensors, volts):
        volts[:] = 0.0


class ProcessProbe(_Base):
    """Raises in step() unless Python's collector is on (the command turns it off only for its imports),
    OPENBLAS_NUM_THREADS is $PROBE_BLAS and NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING is $PROBE_HIGHLIGHT
    (default "1" each, the command's own defaults) (tests/test_cli.py)."""

    name = "process-probe"

    def step(self, t, sensors, volts):
        import gc
        import os
        volts[:] = 0.0
        if not gc.isenabled():
            raise RuntimeError("the garbage collector is off while the run goes on")
        want, got = os.environ.get("PROBE_BLAS", "1"), os.environ.get("OPENBLAS_NUM_THREADS")
        if got != want:
            raise RuntimeError(f"OPENBLAS_NUM_THREADS is {got!r}, expected {want!r}")
        want, got = os.environ.get("PROBE_HIGHLIGHT", "1"), os.environ.get("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING")
        if got != want:
            raise RuntimeError(f"NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING is {got!r}, expected {want!r}")
