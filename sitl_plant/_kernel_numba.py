"""Optional numba build of :func:`sitl_plant.dynamics.rk4_flat` (same source, compiled).

Importing this module raises ImportError when numba is not installed; the dynamics
module then falls back to the pure-Python kernel.

* ``cache=True`` stores the machine code next to the source
  (``sitl_plant/__pycache__``), so only the first import after a change of
  ``dynamics.py`` pays the compile time (a few seconds); later imports load it.
* The signature is explicit (all float64 tuples), so compilation happens here, once,
  and no call can trigger a second specialisation.
* :data:`rk4_flat_numba` is the compiled overload's entry point, not the dispatcher:
  the dispatcher spends about 1 us per call typing the tuple arguments, more than the
  kernel itself. The entry point converts the arguments directly and raises
  TypeError for any it cannot convert (e.g. a list or a wrong-length tuple);
  :func:`sitl_plant.dynamics.step` then falls back to the Python kernel.
"""

from __future__ import annotations

from numba import njit, types

from sitl_plant.dynamics import N_CONSTANTS, rk4_flat

_F = types.float64
_V3 = types.UniTuple(_F, 3)
_V4 = types.UniTuple(_F, 4)
_ARGS = (_V3, _V3, _V4, _V3, _V4, _V4, types.boolean, _F, _V3, _V3, types.UniTuple(_F, N_CONSTANTS))
_RESULT = types.Tuple((_V3, _V3, _V4, _V3, _V4, _V3, types.boolean))

#: The numba dispatcher (type-checked calls; slower per call).
rk4_flat_dispatcher = njit(_RESULT(*_ARGS), cache=True, nogil=True)(rk4_flat)

try:  # the compiled entry point: no per-call type dispatch
    rk4_flat_numba = rk4_flat_dispatcher.overloads[_ARGS].entry_point
except (AttributeError, KeyError):  # pragma: no cover - numba internals changed
    rk4_flat_numba = rk4_flat_dispatcher
