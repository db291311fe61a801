"""A mission's controller and gain overrides reach both the daemon and the simulator."""

from __future__ import annotations

import argparse

from autopilot.commands import fly
from autopilot.mission import load_mission_text
from autopilot.mission.schema import gain_overrides

MISSION = """\
version: 1
name: gains-test
frame: local_enu
defaults:
  controller:
    name: pid
    gains:
      smc.x.alpha: 0.5
items:
  - takeoff: {altitude_m: 2}
  - hover: {duration_s: 1}
  - land: {}
"""


def test_gain_overrides_as_set_strings():
    m = load_mission_text(MISSION, "m.yaml")
    assert gain_overrides(m) == ["smc.x.alpha=0.5"]


def test_fly_applies_mission_controller_and_gains_before_set(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(MISSION)
    parser = argparse.ArgumentParser()
    fly.add_parser(parser.add_subparsers())
    args = parser.parse_args(["fly", str(path), "--set", "smc.y.alpha=0.7"])
    _cfg, quad, _mission, _cascade, name = fly.build(args)
    assert name == "pid"
    assert quad.smc.x.alpha == 0.5  # from the mission
    assert quad.smc.y.alpha == 0.7  # from --set
    args = parser.parse_args(["fly", str(path), "--set", "smc.x.alpha=0.9"])
    assert fly.build(args)[1].smc.x.alpha == 0.9  # --set wins over the mission
