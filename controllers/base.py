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

Speed: a controller may also offer a compiled form, which the co-simulation's compiled loop calls directly
at every sample without returning to Python (ours all do; a pure-Python controller works, at the cost of one
Python round trip per sample). The compiled form is a C-callable kernel over flat float64 buffers, the way
a rig's embedded controller is called:

        kernel: a `Kernel` wrapping a numba @cfunc of signature KERNEL_SIGNATURE:
                f(t, sensors*, n, state*, n, params*, n, volts*, n, tele*, n)
                sensors = [q (N), p_head (N), p_rod (N), p_supply] (the SensorReadings layout),
                volts = (N, 5) row-major, tele = len(telemetry_names)
        kernel_state: float64 array, its mutable state (reset by `reset`)
        kernel_params: float64 array, its read-only parameters

(C function pointers, unlike jitted functions passed as arguments, keep the compiled loop cacheable.)

A scenario names a controller from `controllers.REGISTRY` or by import path (`"mypackage.module:MyController"`);
it is built as `Cls(params, info)` with the scenario's `[control.<name>]` table as `params`.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numba.experimental.function_type  # noqa: F401  (typeof for Kernel)
import numpy as np
from numba import cfunc, njit, types
from numba.core.extending import intrinsic
from numba.core.types.function_type import FunctionType
from numba.core.typing.typeof import typeof_impl


@dataclass(frozen=True)
class PlantInfo:
    """What a controller may know about the plant it drives.

    cylinders/joints: names in actuation order; control_dt: sampling period [s]; nominal: the nominal
    `HydraulicParams` (the model's parameter file, without a scenario's deviations: its `valves` are the
    cartridges' datasheet, its `spool` the four-way spool's); urdf: the nominal kinematics; command_max: the
    cartridges' full-opening commands; valve_block: what the commands drive, "programmable" (the five
    cartridges, valve 1..5 per row) or "four_way_spool" (one spool per cylinder: its signed command [V] in
    column 0 of the row, the rest ignored; a class lists the blocks it can drive in `valve_blocks`, default
    the programmable valve only).
    """

    cylinders: tuple[str, ...]
    joints: tuple[str, ...]
    control_dt: float
    nominal: Any
    urdf: Path | None
    command_max: np.ndarray           # (N, 5) V
    valve_block: str = "programmable"


class SensorReadings:
    """Readings at one sample (arrays reused between samples; copy what you keep).

    t [s]; q (N,) joint encoder angles [rad] (bench: position [m]); p_head, p_rod (N,) chamber pressures [Pa],
    p_supply [Pa] supply pressure transducer. All absolute pressures, with the scenario's noise and quantisation.
    They are views of one flat buffer `values` = [q, p_head, p_rod, p_supply], the layout kernels receive.
    """

    __slots__ = ("t", "values", "q", "p_head", "p_rod")

    def __init__(self, n: int):
        self.t = 0.0
        self.values = np.zeros(3 * n + 1)
        self.q = self.values[:n]
        self.p_head = self.values[n:2 * n]
        self.p_rod = self.values[2 * n:3 * n]

    @property
    def p_supply(self) -> float:
        return float(self.values[-1])


_PTR = types.CPointer(types.float64)
_C_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
#: C signature of a compiled controller kernel (see module doc).
KERNEL_SIGNATURE = types.void(types.float64, _PTR, types.int64, _PTR, types.int64, _PTR, types.int64, _PTR,
                              types.int64, _PTR, types.int64)


class Kernel(types.WrapperAddressProtocol):
    """A compiled controller kernel: a numba @cfunc(KERNEL_SIGNATURE), as a first-class function.

    `Kernel(cfunc)`, or `Kernel(source=f)`: f, a plain function of that signature, is compiled as
    @cfunc(KERNEL_SIGNATURE, cache=True) the first time the kernel is used, so importing the controllers
    compiles (or loads) no kernel that a run does not call (a cold pv-arc run compiled the scripted ones).
    `meanwhile`: `boomsim.jit_cache.njit_one` functions the kernel calls that the process running the loop
    compiles itself while a second process compiles the kernel (a cold cache; `jit_cache.compile_ahead`)."""

    def __init__(self, cfunc=None, *, source=None, meanwhile=()):
        if (cfunc is None) == (source is None):
            raise TypeError("Kernel takes a compiled cfunc or the source function to compile, one of the two")
        self._cfunc, self._source, self.meanwhile = cfunc, source, tuple(meanwhile)

    @property
    def cfunc(self):
        if self._cfunc is None:
            from boomsim.jit_cache import wait_ahead
            wait_ahead(self._source)        # a child process compiling it (a cold cache): load what it wrote
            self._cfunc = compile_kernel(self._source)
        return self._cfunc

    @property
    def source(self):
        """The plain function compiled (None for a Kernel made from a compiled cfunc)."""
        return self._source

    @property
    def loaded(self) -> bool:
        """True once compiled or loaded in this process."""
        return self._cfunc is not None

    def __wrapper_address__(self) -> int:
        return self.cfunc.address

    def signature(self):
        return KERNEL_SIGNATURE

    def __call__(self, t: float, sensors: np.ndarray, state: np.ndarray, params: np.ndarray, volts: np.ndarray,
                 tele: np.ndarray) -> None:
        """Call from Python (tests, the Python-level `step`): arrays must be C-contiguous float64."""
        ptr = lambda a: a.ctypes.data_as(_C_DOUBLE_P)  # noqa: E731
        self.cfunc.ctypes(t, ptr(sensors), sensors.size, ptr(state), state.size, ptr(params), params.size,
                          ptr(volts), volts.size, ptr(tele), tele.size)


_KERNEL_TYPE = FunctionType(KERNEL_SIGNATURE)


def compile_kernel(source):
    """`source` compiled as a kernel (or loaded from numba's cache): the one place a Kernel is compiled, in this
    process or in the child that compiles it ahead (`boomsim.jit_cache.compile_ahead`)."""
    return cfunc(KERNEL_SIGNATURE, cache=True)(source)


@typeof_impl.register(Kernel)
def _typeof_kernel(val, c):
    # one type for every kernel, made once: numba's default builds a new FunctionType at every call into
    # the compiled loop (~10 us, a tenth of a Gymnasium env step)
    return _KERNEL_TYPE


class Controller(Protocol):
    name: str
    telemetry_names: tuple[str, ...]

    def reset(self, info: PlantInfo) -> None: ...

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None: ...

    def telemetry(self, out: np.ndarray) -> None: ...


@intrinsic
def _data_pointer(typingctx, arr):
    """The data pointer of a C-contiguous float64 array, as a double* (for calling kernels from numba)."""
    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data
    return types.CPointer(types.float64)(arr), codegen


@njit(cache=True)
def call_kernel(kernel, t, sensors, state, params, volts, tele):
    """Call a compiled controller kernel from compiled code (the co-simulation loop)."""
    kernel(t, _data_pointer(sensors), sensors.size, _data_pointer(state), state.size, _data_pointer(params),
           params.size, _data_pointer(volts), volts.size, _data_pointer(tele), tele.size)


@cfunc(KERNEL_SIGNATURE, cache=True)
def _no_op(t, sensors, ns, state, nst, params, npar, volts, nv, tele, nt):
    pass


#: stands in for the kernel of a pure-Python controller (the loop then returns to Python at each sample)
NO_KERNEL = Kernel(_no_op)
