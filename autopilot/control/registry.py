"""Name -> controller factory table (the ``--controller`` choices).

Each entry is ``"module:function"``; the function takes a
:class:`autopilot.config.QuadConfig` and returns a :class:`~autopilot.control.base.Cascade`.
Imports are lazy so that one broken controller never stops the others from loading.
"""

from __future__ import annotations

import importlib

from autopilot.config import QuadConfig
from autopilot.control.base import Cascade

CONTROLLERS: dict[str, str] = {
    "smc": "autopilot.control.smc:build_smc",
    "smc-nn": "autopilot.control.smc_nn:build_smc_nn",
    "pid": "autopilot.control.pid:build_pid",
    "se3": "autopilot.control.se3:build_se3",
    "smc-nn-plus": "autopilot.control.smc_nn_plus:build_smc_nn_plus",
}


def controller_names() -> list[str]:
    """Registered controller names, in table order."""
    return list(CONTROLLERS)


def make_controller(name: str, config: QuadConfig) -> Cascade:
    """Build a fresh controller by registered name; ValueError for an unknown one."""
    try:
        target = CONTROLLERS[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}"
        ) from None
    module_name, func_name = target.split(":")
    factory = getattr(importlib.import_module(module_name), func_name)
    return factory(config)
