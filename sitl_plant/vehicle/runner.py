"""The virtual Pixhawk's entry points (kept for ``sitl-plant run`` and existing users).

The vehicle lives in:

* :mod:`sitl_plant.vehicle.core` -- :class:`VirtualPixhawk` (bytes in, bytes out, sim time);
* :mod:`sitl_plant.vehicle.commands` -- what the vehicle does on each MAV_CMD;
* :mod:`sitl_plant.vehicle.param_handler` -- the PARAM protocol;
* :mod:`sitl_plant.vehicle.options` -- command-line options, :func:`build_vehicle`;
* :mod:`sitl_plant.vehicle.loop` -- sockets, :func:`run_vehicle`, :class:`MemoryHilLink`.
"""

from __future__ import annotations

from sitl_plant.vehicle.core import (
    DEFAULT_HOME,
    G0,
    MISSION_MSG_IDS,
    READS_CONFIG_OVERRIDES,
    Link,
    VehicleConfig,
    VirtualPixhawk,
    _drop_frames,
)
from sitl_plant.vehicle.loop import (
    MAX_BATCH_BYTES,
    HoldTimer,
    LinkService,
    MemoryHilLink,
    _batch,
    _open_links,
    _save_params,
    _udp,
    open_memory_link,
    run_vehicle,
)
from sitl_plant.vehicle.options import (
    VehicleOptions,
    _home,
    _host_port,
    add_arguments,
    build_vehicle,
)

__all__ = [
    "DEFAULT_HOME",
    "G0",
    "MAX_BATCH_BYTES",
    "MISSION_MSG_IDS",
    "READS_CONFIG_OVERRIDES",
    "HoldTimer",
    "Link",
    "LinkService",
    "MemoryHilLink",
    "VehicleConfig",
    "VehicleOptions",
    "VirtualPixhawk",
    "_batch",
    "_drop_frames",
    "_home",
    "_host_port",
    "_open_links",
    "_save_params",
    "_udp",
    "add_arguments",
    "build_vehicle",
    "open_memory_link",
    "run_vehicle",
]
