"""The offboard hand-over state machine, phase by phase, with events alone (no sockets)."""

from __future__ import annotations

import pytest

from autopilot.link import codec as C
from autopilot.link import offboard as O
from autopilot.link.offboard import ExitCode, Phase, Stream

OFFBOARD = C.px4_custom_mode("OFFBOARD")
LOITER = C.px4_custom_mode("AUTO.LOITER")
LAND = C.px4_custom_mode("AUTO.LAND")


def hb(mode=LOITER, armed=False, sysid=1, autopilot=12) -> C.Heartbeat:
    return C.Heartbeat(sysid, 1, 2, autopilot, 1 | (128 if armed else 0), mode, 3)


def ack(cmd, result=0) -> C.CommandAck:
    return C.CommandAck(cmd, result, 245, 191)


def kinds(actions, cls):
    return [a for a in actions if isinstance(a, cls)]


def finish(actions) -> O.Finish | None:
    f = kinds(actions, O.Finish)
    return f[0] if f else None


class Driver:
    """Feeds events at a controllable time."""

    def __init__(self, **cfg):
        self.sm = O.Handover(O.HandoverConfig(**cfg))
        self.t = 0.0
        self.actions: list = []

    def ev(self, e) -> list:
        out = self.sm.handle(e)
        self.actions += out
        return out

    def tick(self, dt=0.0, telemetry_ok=True) -> list:
        self.t += dt
        return self.ev(O.Tick(self.t, self.t, telemetry_ok))

    def hb(self, **kw) -> list:
        return self.ev(O.HeartbeatSeen(self.t, hb(**kw)))

    def ack(self, cmd, result=0) -> list:
        return self.ev(O.AckReceived(self.t, ack(cmd, result)))

    def to_handshake(self) -> None:
        out = self.hb()
        assert self.sm.phase is Phase.HANDSHAKE
        req = kinds(out, O.SendRequests)
        assert req and req[0].params == ("MPC_THR_HOVER", "COM_OF_LOSS_T") and req[0].version
        assert O.SetStream(Stream.IDLE) in out

    def to_prestream(self) -> None:
        self.to_handshake()
        self.ev(O.ParamReceived(self.t, C.ParamValue("MPC_THR_HOVER", 0.4, 9)))
        self.ev(O.ParamReceived(self.t, C.ParamValue("COM_OF_LOSS_T", 1.0, 9)))
        self.ev(O.VersionReceived(self.t, C.AutopilotVersion(0xECFF, 0x010E0300)))
        out = self.tick(0.01)
        assert self.sm.phase is Phase.PRESTREAM and O.SetStream(Stream.IDLE) in out

    def stream(self, seconds: float, rate=100.0) -> list:
        out = []
        for _ in range(int(round(seconds * rate))):
            self.t += 1.0 / rate
            out += self.ev(O.SetpointSent(self.t, self.t))
        return out

    def to_offboard(self) -> None:
        self.to_prestream()
        out = self.stream(1.05)
        assert self.sm.phase is Phase.OFFBOARD
        assert O.SendCommand("set_mode", "OFFBOARD") in out

    def to_arm(self) -> None:
        self.to_offboard()
        self.ack(176)
        out = self.hb(mode=OFFBOARD)
        assert self.sm.phase is Phase.ARM and O.SendCommand("arm") in out

    def to_mission(self) -> None:
        self.to_arm()
        self.ack(400)
        out = self.hb(mode=OFFBOARD, armed=True)
        assert self.sm.phase is Phase.MISSION
        assert kinds(out, O.StartMission) and O.SetStream(Stream.MISSION) in out


# ---------------------------------------------------------------- CONNECT
def test_connect_times_out_without_heartbeat():
    d = Driver(heartbeat_timeout_s=2.0)
    d.tick()
    assert finish(d.tick(1.9)) is None
    f = finish(d.tick(0.2))
    assert f.code == ExitCode.NO_VEHICLE and "no vehicle heartbeat" in f.message
    assert d.sm.phase is Phase.FAILED
    assert d.sm.handle(O.Tick(99.0)) == []  # finished machines stay finished


def test_connect_wrong_sysid_names_what_was_heard():
    d = Driver(heartbeat_timeout_s=2.0, sysid=1)
    d.tick()
    d.hb(sysid=3)
    assert d.sm.phase is Phase.CONNECT
    f = finish(d.tick(2.5))
    assert f.code == ExitCode.WRONG_VEHICLE and "heard system(s) 3" in f.message


def test_connect_refuses_non_px4():
    d = Driver()
    f = finish(d.hb(autopilot=3))
    assert f.code == ExitCode.WRONG_VEHICLE and "not a PX4" in f.message
    assert not kinds(d.actions, O.SendCommand)


# ---------------------------------------------------------------- HANDSHAKE
def test_handshake_waits_for_params_then_telemetry():
    d = Driver()
    d.to_handshake()
    d.tick(0.1)
    assert d.sm.phase is Phase.HANDSHAKE  # params missing, not timed out
    d.ev(O.ParamReceived(d.t, C.ParamValue("MPC_THR_HOVER", 0.4, 9)))
    d.ev(O.ParamReceived(d.t, C.ParamValue("COM_OF_LOSS_T", 1.0, 9)))
    d.ev(O.VersionReceived(d.t, C.AutopilotVersion(0xECFF, 0x010E0300)))
    d.tick(0.1, telemetry_ok=False)
    assert d.sm.phase is Phase.HANDSHAKE  # no telemetry yet
    d.tick(0.1, telemetry_ok=True)
    assert d.sm.phase is Phase.PRESTREAM
    assert d.sm.params == {"MPC_THR_HOVER": 0.4, "COM_OF_LOSS_T": 1.0}


def test_handshake_timeout_goes_on_with_configured_values():
    d = Driver(handshake_timeout_s=1.0)
    d.to_handshake()
    d.tick(0.5)
    assert d.sm.phase is Phase.HANDSHAKE
    out = d.tick(0.6)
    assert d.sm.phase is Phase.PRESTREAM
    assert any("handshake incomplete" in s.text for s in kinds(out, O.Status))


def test_handshake_without_telemetry_fails():
    d = Driver(handshake_timeout_s=1.0, telemetry_timeout_s=1.0)
    d.to_handshake()
    f = finish(d.tick(2.5, telemetry_ok=False))
    assert f.code == ExitCode.NO_VEHICLE and "telemetry" in f.message


def test_already_armed_vehicle_is_refused_and_not_streamed_to():
    d = Driver(handshake_timeout_s=0.5)
    out = d.hb(armed=True)
    assert O.SetStream(Stream.IDLE) not in out
    f = finish(d.tick(1.0))
    assert f.code == ExitCode.ALREADY_ARMED
    assert not kinds(d.actions, O.SendCommand)


# ---------------------------------------------------------------- PRESTREAM
def test_prestream_needs_one_second_in_both_clocks_and_a_minimum_count():
    d = Driver()
    d.to_prestream()
    d.stream(0.9)
    assert d.sm.phase is Phase.PRESTREAM
    # fast vehicle clock but < 1 s monotonic: still waiting
    d2 = Driver()
    d2.to_prestream()
    for i in range(200):
        d2.ev(O.SetpointSent(d2.t + i * 0.001, d2.t + i * 0.02))
    assert d2.sm.phase is Phase.PRESTREAM
    # a slow stream (2 setpoints in 1.2 s) is not enough either
    d3 = Driver()
    d3.to_prestream()
    d3.ev(O.SetpointSent(d3.t, d3.t))
    d3.ev(O.SetpointSent(d3.t + 1.2, d3.t + 1.2))
    assert d3.sm.phase is Phase.PRESTREAM
    d.stream(0.15)
    assert d.sm.phase is Phase.OFFBOARD


# ---------------------------------------------------------------- OFFBOARD
def test_offboard_accepted_waits_for_heartbeat_then_arms():
    d = Driver()
    d.to_offboard()
    out = d.ack(176)
    assert d.sm.phase is Phase.OFFBOARD and not kinds(out, O.SendCommand)
    out = d.hb(mode=OFFBOARD)
    assert d.sm.phase is Phase.ARM and O.SendCommand("arm") in out


@pytest.mark.parametrize(
    "result,name", [(2, "DENIED"), (3, "UNSUPPORTED"), (4, "FAILED"), (6, "CANCELLED")]
)
def test_offboard_refusals_end_cleanly(result, name):
    d = Driver()
    d.to_offboard()
    f = finish(d.ack(176, result))
    assert f.code == ExitCode.OFFBOARD_REFUSED and name in f.message
    assert O.SendCommand("arm") not in d.actions
    assert O.SetStream(Stream.OFF) in d.actions


def test_offboard_temporarily_rejected_retries_bounded():
    d = Driver(retry_delay_s=0.5, max_attempts=3)
    d.to_offboard()
    for attempt in (2, 3):
        d.ack(176, 1)
        assert not kinds(d.tick(0.4), O.SendCommand)
        out = d.tick(0.2)
        assert O.SendCommand("set_mode", "OFFBOARD") in out, attempt
    f = finish(d.ack(176, 1))
    assert f.code == ExitCode.OFFBOARD_REFUSED and "TEMPORARILY_REJECTED" in f.message


def test_offboard_in_progress_keeps_waiting_then_accepted():
    d = Driver(ack_timeout_s=1.0)
    d.to_offboard()
    d.tick(0.9)
    d.ack(176, 5)
    assert not kinds(d.tick(0.9), O.SendCommand)  # timer restarted by IN_PROGRESS
    d.ack(176, 0)
    d.hb(mode=OFFBOARD)
    assert d.sm.phase is Phase.ARM


def test_no_ack_is_retried_then_fails():
    d = Driver(ack_timeout_s=0.5, max_attempts=3)
    d.to_offboard()
    sends = 1
    for _ in range(10):
        out = d.tick(0.6)
        sends += len([a for a in out if a == O.SendCommand("set_mode", "OFFBOARD")])
        if finish(out):
            break
    assert sends == 3
    assert d.sm.result.code == ExitCode.OFFBOARD_REFUSED and "no COMMAND_ACK" in d.sm.result.message


def test_accepted_but_never_confirmed_fails():
    d = Driver(confirm_timeout_s=1.0)
    d.to_offboard()
    d.ack(176)
    d.hb(mode=LOITER)
    f = finish(d.tick(1.5))
    assert f.code == ExitCode.OFFBOARD_REFUSED and "never confirmed" in f.message


def test_acks_for_other_commands_are_ignored():
    d = Driver()
    d.to_offboard()
    d.ack(400, 2)  # not the pending command
    d.ack(511, 4)
    assert d.sm.phase is Phase.OFFBOARD and d.sm.result is None


# ---------------------------------------------------------------- ARM
def test_arm_refused_ends_cleanly():
    d = Driver(retry_delay_s=0.1, max_attempts=2)
    d.to_arm()
    d.ack(400, 1)
    d.tick(0.2)
    f = finish(d.ack(400, 1))
    assert f.code == ExitCode.ARM_REFUSED and "TEMPORARILY_REJECTED" in f.message
    assert O.SendCommand("disarm") not in d.actions  # never armed: nothing to undo


def test_arm_refused_but_heartbeat_armed_disarms():
    d = Driver()
    d.to_arm()
    d.sm.vehicle = hb(mode=OFFBOARD, armed=True)  # inconsistent vehicle: shows armed
    out = d.ack(400, 2)
    assert O.SendCommand("disarm") in out and finish(out).code == ExitCode.ARM_REFUSED


def test_lost_acks_are_covered_by_heartbeat_confirmation():
    d = Driver()
    d.to_offboard()
    out = d.hb(mode=OFFBOARD)  # no ACK, but the vehicle is in OFFBOARD
    assert d.sm.phase is Phase.ARM and O.SendCommand("arm") in out
    assert any("heartbeat confirms" in s.text for s in kinds(out, O.Status))
    out = d.hb(mode=OFFBOARD, armed=True)
    assert d.sm.phase is Phase.MISSION


def test_arm_accepted_starts_mission():
    d = Driver()
    d.to_mission()


# ---------------------------------------------------------------- MISSION
def test_leaving_offboard_during_mission_stops_commanding():
    d = Driver()
    d.to_mission()
    out = d.hb(mode=C.px4_custom_mode("POSCTL"), armed=True)
    f = finish(out)
    assert f.code == ExitCode.MODE_LOST and "POSCTL" in f.message
    assert O.SetStream(Stream.OFF) in out


def test_disarm_during_mission_stops():
    d = Driver()
    d.to_mission()
    f = finish(d.hb(mode=OFFBOARD, armed=False))
    assert f.code == ExitCode.MODE_LOST


# ---------------------------------------------------------------- LANDING
def test_mission_done_lands_and_waits_for_landed_and_disarmed():
    d = Driver()
    d.to_mission()
    out = d.ev(O.MissionDone(d.t))
    assert d.sm.phase is Phase.LANDING and O.SendCommand("set_mode", "AUTO.LAND") in out
    d.ack(176)
    out = d.hb(mode=LAND, armed=True)
    assert O.SetStream(Stream.HOLD) in out and d.sm.result is None
    d.ev(O.LandedState(d.t, C.MAV_LANDED_STATE_IN_AIR))
    d.hb(mode=LAND, armed=True)
    assert d.sm.result is None
    d.ev(O.LandedState(d.t, C.MAV_LANDED_STATE_ON_GROUND))
    assert d.sm.result is None  # landed but still armed
    f = finish(d.hb(mode=LAND, armed=False))
    assert f.code == ExitCode.OK and d.sm.phase is Phase.DONE


def test_loiter_end_finishes_when_in_loiter():
    d = Driver()
    d.sm.end_mode = "AUTO.LOITER"
    d.to_mission()
    d.ev(O.MissionDone(d.t))
    d.ack(176)
    f = finish(d.hb(mode=LOITER, armed=True))
    assert f.code == ExitCode.OK and "AUTO.LOITER" in f.message


def test_land_timeout_is_reported():
    d = Driver(land_timeout_s=5.0)
    d.to_mission()
    d.ev(O.MissionDone(d.t))
    d.ack(176)
    d.hb(mode=LAND, armed=True)
    f = finish(d.tick(6.0))
    assert f.code == ExitCode.LAND_FAILED


def test_land_refused_falls_back_then_reports():
    d = Driver()
    d.sm.end_mode = "AUTO.LOITER"
    d.to_mission()
    d.ev(O.MissionDone(d.t))
    out = d.ack(176, 2)
    assert O.SendCommand("set_mode", "AUTO.LAND") in out
    f = finish(d.ack(176, 2))
    assert f.code == ExitCode.LAND_FAILED and "COM_OBL_RC_ACT" in f.message


# ---------------------------------------------------------------- ABORT
def test_abort_before_flight_finishes_without_commands():
    d = Driver()
    d.to_prestream()
    out = d.ev(O.Abort(d.t, "SIGINT received", "AUTO.LOITER", ExitCode.SIGINT))
    assert finish(out).code == ExitCode.SIGINT
    assert not kinds(out, O.SendCommand)


def test_abort_in_flight_hands_over_and_finishes_with_its_code():
    d = Driver()
    d.to_mission()
    out = d.ev(O.Abort(d.t, "geofence exit", "AUTO.LAND", ExitCode.GEOFENCE, Stream.HOLD, True))
    assert d.sm.phase is Phase.ABORTING
    assert O.SendCommand("set_mode", "AUTO.LAND") in out and O.SetStream(Stream.HOLD) in out
    # a second failsafe does not restart the hand-back
    assert d.ev(O.Abort(d.t, "SIGINT", "AUTO.LOITER", ExitCode.SIGINT)) == []
    d.ack(176)
    d.hb(mode=LAND, armed=True)
    assert d.sm.result is None  # waits for landed
    d.ev(O.LandedState(d.t, C.MAV_LANDED_STATE_ON_GROUND))
    f = finish(d.hb(mode=LAND, armed=False))
    assert f.code == ExitCode.GEOFENCE and "geofence" in f.message


def test_link_loss_abort_stops_streaming_and_gives_up_bounded():
    d = Driver(ack_timeout_s=0.5, max_attempts=2)
    d.to_mission()
    out = d.ev(O.Abort(d.t, "telemetry lost", "AUTO.LOITER", ExitCode.LINK_LOST, Stream.OFF))
    assert O.SetStream(Stream.OFF) in out and O.SendCommand("set_mode", "AUTO.LOITER") in out
    for _ in range(20):
        if d.sm.result:
            break
        d.tick(0.6, telemetry_ok=False)
    assert d.sm.result.code == ExitCode.LINK_LOST
    sent = [a for a in d.actions if isinstance(a, O.SendCommand)]
    assert O.SendCommand("set_mode", "AUTO.LAND") in sent  # fallback tried once
    assert len(sent) <= 2 + 2 + 2  # arm/offboard + 2 loiter + 2 land


def test_link_dead_while_landing_finishes():
    d = Driver()
    d.to_mission()
    d.ev(O.MissionDone(d.t))
    f = finish(d.ev(O.LinkDead(d.t, 6.0)))
    assert f.code == ExitCode.LINK_LOST and "no telemetry" in f.message
