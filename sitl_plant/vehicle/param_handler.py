"""The PARAM protocol on the vehicle's links (PX4's answers), over :class:`ParamStore`.

PARAM_REQUEST_LIST: every parameter on the requesting link; PARAM_REQUEST_READ (by name or
index): one PARAM_VALUE there; PARAM_SET: the (new or refused, unchanged) value broadcast
on every link, as PX4 does. An unknown name gets no answer (PX4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from sitl_plant.vehicle.params import ParamValue

if TYPE_CHECKING:
    from sitl_plant.vehicle.core import Link, VirtualPixhawk

#: minimum sim time [s] between two full parameter lists on one link
LIST_INTERVAL_S = 0.5

PARAM_MSG_IDS = frozenset(
    {
        M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
        M.MAVLINK_MSG_ID_PARAM_SET,
    }
)


def param_value(mav: M.MAVLink, pv: ParamValue) -> M.MAVLink_param_value_message:
    """PARAM_VALUE for ``pv`` (INT32 values travel bytewise, as PX4 sends them)."""
    return mav.param_value_encode(
        pv.param_id.encode("ascii"), pv.wire_value, pv.param_type, pv.param_count,
        pv.param_index,
    )  # fmt: skip


def handle(vp: VirtualPixhawk, ln: Link, msg) -> None:
    """One PARAM_* message addressed to us, received on link ``ln``."""
    mid = msg.get_msgId()
    mav = vp._builder.mav
    store = vp.params
    if mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
        # one full list per link per LIST_INTERVAL_S of sim time: a repeated request
        # while one is going out restarts nothing (PX4 streams the list at its link rate)
        last = ln.param_list_t_s
        if last is not None and 0.0 <= vp.t_s - last < LIST_INTERVAL_S:
            vp.count("param_list_throttled")
            return
        ln.param_list_t_s = vp.t_s
        for pv in store.handle_request_list():
            ln.pack(param_value(mav, pv))
    elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
        for pv in store.handle_request_read(msg.param_id, msg.param_index):
            ln.pack(param_value(mav, pv))
    elif mid == M.MAVLINK_MSG_ID_PARAM_SET:
        before = store.values()
        for pv in store.handle_set(msg.param_id, msg.param_value, msg.param_type):
            vp._broadcast(param_value(mav, pv))
        if store.values() != before:
            vp._p = store.values()
            vp.params_dirty = True
