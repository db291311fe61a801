"""Mission YAML validation: every bad file's exact errors and lines, fuzzing, CLI exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.cli import main as cli_main
from autopilot.mission import load_mission, load_mission_text
from autopilot.mission.schema import Goto, Hover, PathItem, Rtl, Step, Takeoff
from autopilot.yamlio import ConfigError

REPO = Path(__file__).resolve().parent.parent
BAD = REPO / "tests" / "data" / "bad_missions"
MISSIONS = REPO / "config" / "missions"

# file -> (unreadable, [(line, column, key_path, message), ...]) -- exact.
CASES = {
    "above_fence_altitude.yaml": (
        False,
        [
            (
                7,
                16,
                "items[1].step.by",
                "altitude 11 m is above the geofence; expected at most 10 m",
            ),
        ],
    ),
    "alias_bomb.yaml": (  # a "billion laughs": 9**9 strings if expanded
        True,
        [
            (
                5,
                8,
                "",
                "YAML alias '*a' is not allowed (aliases can blow up size)",
            ),
        ],
    ),
    "bad_date_scalar.yaml": (
        False,
        [
            (
                2,
                7,
                "name",
                ("invalid value '2020-13-45' (month must be in 1..12); expected a plain value"),
            ),
        ],
    ),
    "bad_frame.yaml": (
        False,
        [
            (
                3,
                8,
                "frame",
                "expected one of 'local_ned', 'local_enu', 'global', got 'local_nue'",
            ),
        ],
    ),
    "bad_home.yaml": (
        False,
        [
            (
                4,
                7,
                "home.lon_deg",
                "missing required key",
            ),
            (
                4,
                23,
                "home.lon",
                ("unknown key; did you mean 'lon_deg'? (allowed: lat_deg, lon_deg, alt_m)"),
            ),
        ],
    ),
    "bad_version.yaml": (
        False,
        [
            (
                1,
                10,
                "version",
                "expected one of 1, got 2",
            ),
        ],
    ),
    "below_ground.yaml": (
        False,
        [
            (
                6,
                22,
                "items[1].goto.position",
                "altitude -1 m is below home; expected at least 0 m",
            ),
        ],
    ),
    "bool_as_number.yaml": (
        False,
        [
            (
                6,
                25,
                "items[1].hover.duration_s",
                "expected a number, got boolean True",
            ),
        ],
    ),
    "cruise_above_max.yaml": (
        False,
        [
            (
                5,
                21,
                "defaults.cruise_speed_m_s",
                "speed 3 m/s is above the maximum; expected at most 2 m/s",
            ),
        ],
    ),
    "duplicate_key.yaml": (
        True,
        [
            (
                6,
                33,
                "items[1].goto.position",
                "duplicate key (first at line 6)",
            ),
        ],
    ),
    "empty_items.yaml": (
        False,
        [
            (
                4,
                8,
                "items",
                ("mission has no items; expected at least one (e.g. '- takeoff: {altitude_m: 2}')"),
            ),
        ],
    ),
    "empty_path.yaml": (
        False,
        [
            (
                6,
                20,
                "items[1].path.points",
                "expected at least 1 entries",
            ),
        ],
    ),
    "fence_radius_and_box.yaml": (
        False,
        [
            (
                5,
                3,
                "geofence",
                "expected at most one of 'radius_m' or 'box'",
            ),
        ],
    ),
    "first_not_takeoff.yaml": (
        False,
        [
            (
                5,
                5,
                "items[0]",
                "'goto' item but the vehicle starts on the ground; expected 'takeoff'",
            ),
        ],
    ),
    "global_bad_latitude.yaml": (
        False,
        [
            (
                6,
                22,
                "items[1].goto.position",
                "latitude 97 deg, expected within [-90, 90]",
            ),
        ],
    ),
    "global_step_by.yaml": (
        False,
        [
            (
                7,
                16,
                "items[1].step.by",
                "a relative 'by' step is not defined in frame 'global'; expected 'to'",
            ),
        ],
    ),
    "goto_after_land.yaml": (
        False,
        [
            (
                7,
                5,
                "items[2]",
                (
                    "'hover' item but the vehicle is on the ground after the "
                    "previous item; expected 'takeoff'"
                ),
            ),
        ],
    ),
    "inf_value.yaml": (
        False,
        [
            (
                5,
                27,
                "items[0].takeoff.altitude_m",
                "expected a finite number, got inf",
            ),
        ],
    ),
    "items_not_list.yaml": (
        False,
        [
            (
                5,
                3,
                "items",
                "expected a list of items, got a mapping",
            ),
        ],
    ),
    "max_speed_above_config.yaml": (
        False,
        [
            (
                5,
                18,
                "defaults.max_speed_m_s",
                "speed 12 m/s is above the configured maximum; expected at most 5 m/s",
            ),
        ],
    ),
    "merge_key.yaml": (
        True,
        [
            (
                5,
                3,
                "defaults",
                "YAML merge keys are not allowed",
            ),
        ],
    ),
    "missing_altitude.yaml": (
        False,
        [
            (
                5,
                14,
                "items[0].takeoff.altitude_m",
                "missing required key",
            ),
        ],
    ),
    "missing_items.yaml": (
        False,
        [
            (
                1,
                1,
                "items",
                "missing required key",
            ),
        ],
    ),
    "missing_position.yaml": (
        False,
        [
            (
                6,
                11,
                "items[1].goto.position",
                "missing required key",
            ),
        ],
    ),
    "missing_version.yaml": (
        False,
        [
            (
                1,
                1,
                "version",
                "missing required key",
            ),
        ],
    ),
    "multiple_errors.yaml": (
        False,
        [
            (
                6,
                5,
                "items[0]",
                "'goto' item but the vehicle starts on the ground; expected 'takeoff'",
            ),
            (
                6,
                44,
                "items[0].goto.speed_m_s",
                "speed 9 m/s is above the maximum; expected at most 5 m/s",
            ),
            (
                7,
                25,
                "items[1].hover.duration_s",
                "expected a value at least 0.0, got -2.0",
            ),
            (
                8,
                34,
                "items[2].goto.yaw",
                (
                    "unknown key; did you mean 'yaw_deg'? (allowed: position, "
                    "speed_m_s, yaw_deg, hold_s, acceptance_radius_m)"
                ),
            ),
            (
                9,
                32,
                "items[3].path.points[1]",
                "altitude 20 m is above the geofence; expected at most 8 m",
            ),
        ],
    ),
    "nan_value.yaml": (
        False,
        [
            (
                6,
                26,
                "items[1].goto.position[1]",
                "expected a finite number, got nan",
            ),
        ],
    ),
    "negative_hold.yaml": (
        False,
        [
            (
                6,
                35,
                "items[1].step.hold_s",
                "expected a value at least 0.0, got -5.0",
            ),
        ],
    ),
    "negative_hover.yaml": (
        False,
        [
            (
                6,
                25,
                "items[1].hover.duration_s",
                "expected a value at least 0.0, got -1.0",
            ),
        ],
    ),
    "not_utf8.yaml": (
        True,
        [
            (
                2,
                1,
                "",
                "not valid UTF-8 (byte offset 20)",
            ),
        ],
    ),
    "outside_box.yaml": (
        False,
        [
            (
                12,
                11,
                "items[1].path.points[1]",
                (
                    "waypoint outside the geofence: (east 1.00, north 7.00) m is "
                    "outside the fence box, expected east in [-5, 5] and north in "
                    "[-5, 5]"
                ),
            ),
        ],
    ),
    "outside_radius.yaml": (
        False,
        [
            (
                7,
                22,
                "items[1].goto.position",
                (
                    "waypoint outside the geofence: 30.00 m from home, expected "
                    "at most 20 m (fence radius)"
                ),
            ),
        ],
    ),
    "position_two_values.yaml": (
        False,
        [
            (
                6,
                22,
                "items[1].goto.position",
                "expected a list of 3, got 2",
            ),
        ],
    ),
    "root_is_list.yaml": (
        False,
        [
            (
                1,
                1,
                "",
                "expected a mapping with version, name, frame and items",
            ),
        ],
    ),
    "speed_above_max.yaml": (
        False,
        [
            (
                6,
                44,
                "items[1].goto.speed_m_s",
                "speed 7.5 m/s is above the maximum; expected at most 5 m/s",
            ),
        ],
    ),
    "step_both.yaml": (
        False,
        [
            (
                6,
                11,
                "items[1].step",
                "expected exactly one of 'by' or 'to'",
            ),
        ],
    ),
    "syntax_error.yaml": (
        True,
        [
            (
                7,
                1,
                "",
                "YAML syntax error: expected ',' or '}', but got '<stream end>'",
            ),
        ],
    ),
    "tab_indent.yaml": (
        True,
        [
            (
                5,
                1,
                "",
                "tab character in indentation; use spaces",
            ),
        ],
    ),
    "takeoff_above_fence.yaml": (
        False,
        [
            (
                6,
                27,
                "items[0].takeoff.altitude_m",
                "altitude 12 m is above the geofence; expected at most 10 m",
            ),
        ],
    ),
    "two_kinds_in_item.yaml": (
        False,
        [
            (
                5,
                5,
                "items[0]",
                (
                    "expected exactly one item kind per list entry (takeoff, "
                    "goto, step, path, hover, land, rtl, command), got keys: takeoff, goto"
                ),
            ),
        ],
    ),
    "unknown_item_key.yaml": (
        False,
        [
            (
                6,
                33,
                "items[1].goto.hold",
                (
                    "unknown key; did you mean 'hold_s'? (allowed: position, "
                    "speed_m_s, yaw_deg, hold_s, acceptance_radius_m)"
                ),
            ),
        ],
    ),
    "unknown_item_kind.yaml": (
        False,
        [
            (
                6,
                5,
                "items[1].hoover",
                (
                    "unknown item kind; did you mean 'hover'? (allowed: takeoff, "
                    "goto, step, path, hover, land, rtl, command)"
                ),
            ),
        ],
    ),
    "unknown_top_key.yaml": (
        False,
        [
            (
                4,
                1,
                "defualts",
                (
                    "unknown key; did you mean 'defaults'? (allowed: version, "
                    "name, frame, home, start, defaults, geofence, rally, items)"
                ),
            ),
        ],
    ),
    "wrong_type_position.yaml": (
        False,
        [
            (
                6,
                22,
                "items[1].goto.position",
                "expected a list, got number 5",
            ),
        ],
    ),
    "wrong_type_speed.yaml": (
        False,
        [
            (
                6,
                44,
                "items[1].goto.speed_m_s",
                "expected a number, got str 'fast'",
            ),
        ],
    ),
    # the controller and its gain overrides (defaults.controller) are validated too
    "unknown_controller.yaml": (
        False,
        [
            (
                5,
                22,
                "defaults.controller.name",
                "expected one of 'smc', 'smc-nn', 'pid', 'se3', 'smc-nn-plus', got 'lqr'",
            ),
        ],
    ),
    "unknown_gain_key.yaml": (
        False,
        [
            (
                7,
                13,
                "defaults.controller.gains.smc.x.alpah",
                "unknown gain key of 'smc.x'; did you mean 'alpha'? (allowed: alpha, beta)",
            ),
            (
                7,
                31,
                "defaults.controller.gains.nn.gamma",
                "'nn.gamma' is not a single number; expected a path to a number",
            ),
            (
                7,
                46,
                "defaults.controller.gains.smc.x.alpha.more",
                "'smc.x.alpha' has no key 'more'; expected a path to a number",
            ),
        ],
    ),
    "gain_out_of_range.yaml": (  # extra_gains.se3.kp_x is free: left to the controller
        False,
        [
            (
                8,
                19,
                "defaults.controller.gains.smc.z.beta",
                "expected a value greater than 0.0, got -1.0",
            ),
            (
                9,
                28,
                "defaults.controller.gains.limits.tilt_max_deg",
                "expected a value less than 80.0, got 85.0",
            ),
        ],
    ),
    # fences, rally points and pass-through commands (issue 13)
    "fence_polygon_two_points.yaml": (
        False,
        [
            (6, 33, "geofence.polygons[0].points", "expected at least 3 entries"),
            (8, 19, "geofence.circles[0].inclusion", "expected true or false, got str 'maybe'"),
        ],
    ),
    "fence_empty.yaml": (
        False,
        [
            (4, 11, "geofence", "an empty geofence; expected at least one of max_altitude_m, "
             "radius_m, box, polygons, circles"),
        ],
    ),
    "waypoint_in_exclusion_circle.yaml": (
        False,
        [
            (11, 22, "items[1].goto.position",
             "waypoint inside exclusion fence geofence.circles[0]"),
            (12, 22, "items[2].goto.position",
             "waypoint outside every inclusion fence (geofence.polygons / geofence.circles)"),
        ],
    ),
    "bad_command_items.yaml": (
        False,
        [
            (7, 19, "items[1].command.id",
             "expected one of 93, 195, 197, 201, 203, 206, 211, 214, 2000, 2001, got 31000"),
            (8, 32, "items[2].command.params[0]",
             "NAV_DELAY (93): a delay [s] >= 0 is required; the time-of-day form "
             "(param1 = -1) is not supported"),
            (9, 33, "items[3].command.params[0]",
             "DO_SET_ROI (201): ROI mode 7.0; expected 0 (none), 1 (next waypoint), "
             "2 (waypoint index) or 3 (location)"),
            (10, 45, "items[4].command.params[4]", "latitude 95 deg, expected within [-90, 90]"),
            (11, 32, "items[5].command.params", "expected a list of 7, got 3"),
        ],
    ),
    "rally_below_home.yaml": (
        False,
        [(6, 5, "rally[1]", "altitude -3 m is below home; expected at least 0 m")],
    ),
}  # fmt: skip


def test_at_least_30_bad_files_all_covered():
    files = sorted(p.name for p in BAD.glob("*.yaml"))
    assert len(files) >= 30
    assert files == sorted(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_mission_exact_errors(name):
    unreadable, expected = CASES[name]
    path = BAD / name
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    err = info.value
    assert err.unreadable is unreadable
    got = [(i.line, i.column, i.key_path, i.message) for i in err.issues]
    assert got == expected
    for i in err.issues:
        assert i.file == str(path)
        assert str(i).startswith(f"{path}:{i.line}:{i.column}: ")


def test_oversized_file_is_unreadable(tmp_path):
    p = tmp_path / "big.yaml"
    body = "version: 1\nname: big\nframe: local_enu\nitems:\n  - takeoff: {altitude_m: 2}\n"
    p.write_text(body + "#" * (1 << 20) + "\n")
    with pytest.raises(ConfigError) as info:
        load_mission(p)
    assert info.value.unreadable
    assert [(i.line, i.message) for i in info.value.issues] == [
        (1, f"file is {p.stat().st_size} bytes; the limit is 1 MiB")
    ]
    with pytest.raises(ConfigError, match="over 1 MiB"):
        load_mission_text(p.read_text(), "big.yaml")


def test_configured_max_speed_is_enforced():
    text = (MISSIONS / "survey.yaml").read_text()
    load_mission_text(text, "survey.yaml")  # 2 m/s goto is fine at 5 m/s
    with pytest.raises(ConfigError) as info:
        load_mission_text(text, "survey.yaml", max_speed_m_s=1.8)
    msgs = [(i.line, i.key_path, i.message) for i in info.value.issues]
    assert msgs == [
        (
            28,
            "items[3].goto.speed_m_s",
            "speed 2 m/s is above the maximum; expected at most 1.8 m/s",
        )
    ]


@pytest.mark.parametrize("name", ["step", "track", "survey", "global_square"])
def test_examples_are_valid(name):
    m = load_mission(MISSIONS / f"{name}.yaml")
    assert m.version == 1 and m.items
    assert isinstance(m.items[0], Takeoff)


def test_item_forms_and_values():
    text = """
version: 1
name: forms
frame: local_ned
start: airborne
defaults: {controller: {name: smc, gains: {smc.x.alpha: 0.3}}}
items:
  - goto: {position: [1, 2, -3], hold_s: 1.5, yaw_deg: 45}
  - step: {to: [1, 2, -4]}
  - path: {points: [[0, 0, -3]], speed_m_s: 0.5}
  - hover: {duration_s: 0}
  - rtl:
"""
    m = load_mission_text(text, "forms.yaml")
    kinds = [type(i) for i in m.items]
    assert kinds == [Goto, Step, PathItem, Hover, Rtl]
    assert m.items[0] == Goto(position=(1.0, 2.0, -3.0), hold_s=1.5, yaw_deg=45.0)
    assert m.defaults.controller.name == "smc"
    assert m.defaults.controller.gains == {"smc.x.alpha": 0.3}
    assert m.start == "airborne" and m.frame == "local_ned"


def test_land_then_takeoff_is_allowed():
    text = (
        "version: 1\nname: t\nframe: local_enu\nitems:\n  - takeoff: {altitude_m: 1}\n"
        "  - land\n  - takeoff: {altitude_m: 2}\n  - land\n"
    )
    assert len(load_mission_text(text, "t.yaml").items) == 4


def test_cli_validate_exit_codes(tmp_path, capsys):
    assert cli_main(["mission", "validate", str(MISSIONS / "step.yaml")]) == 0
    assert "valid" in capsys.readouterr().out
    assert cli_main(["mission", "validate", str(BAD / "multiple_errors.yaml")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 6 and err[-1].endswith("invalid (5 errors)")
    assert err[0].startswith(f"{BAD / 'multiple_errors.yaml'}:6:5: items[0]: ")
    assert cli_main(["mission", "validate", str(BAD / "not_utf8.yaml")]) == 2
    assert cli_main(["mission", "validate", str(tmp_path / "missing.yaml")]) == 2
    capsys.readouterr()
    # the configured maximum speed: survey.yaml has a 2 m/s goto
    survey = str(MISSIONS / "survey.yaml")
    assert cli_main(["mission", "validate", survey, "--max-speed", "2.0"]) == 0
    capsys.readouterr()
    assert cli_main(["mission", "validate", survey, "--max-speed", "1.8"]) == 1
    err = capsys.readouterr().err
    assert f"{survey}:28:" in err and "expected at most 1.8 m/s" in err


def test_cli_validate_console_script():
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "mission", "validate", str(BAD / "bad_frame.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert ":3:8: frame: expected one of 'local_ned', 'local_enu', 'global'" in r.stderr


# --------------------------------------------------------------------------- fuzzing
_FRAGMENTS = [
    "version: 1\n",
    "name: x\n",
    "frame: local_enu\n",
    "frame: global\n",
    "items:\n",
    "  - takeoff: {altitude_m: 2}\n",
    "  - land\n",
    "  - goto: {position: [1, 2, 3]}\n",
    "  - path: {points: [[1, 1, 1]]}\n",
    "  - step: {by: [1, 1, 1]}\n",
    "defaults:\n",
    "  cruise_speed_m_s: 1e400\n",
    "home: {lat_deg: 1, lon_deg: 2}\n",
    "&a [1]\n",
    "*a\n",
    "geofence: {max_altitude_m: 3, radius_m: 1}\n",
    "  - hover: {duration_s: -1}\n",
    "\t\n",
    "? [a]\n: b\n",
    "!!python/object:os.system x\n",
    "2020-13-45\n",
    "- ]\n",
    "items: 3\n",
    "  -\n",
    "  - {}\n",
    "  - [1]\n",
    "  - step:\n      to: [0, 0, .nan]\n",
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.one_of(
        st.text(max_size=300),
        st.lists(st.sampled_from(_FRAGMENTS), max_size=12).map("".join),
        st.tuples(
            st.lists(st.sampled_from(_FRAGMENTS), max_size=8).map("".join),
            st.text(max_size=40),
        ).map(lambda t: t[0] + t[1]),
    )
)
def test_fuzz_loader_raises_only_config_error(text):
    try:
        m = load_mission_text(text, "fuzz.yaml")
    except ConfigError as exc:
        assert exc.issues
        for i in exc.issues:
            assert i.file == "fuzz.yaml" and i.line >= 1 and i.column >= 1
    else:
        assert m.items


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_bytes_via_file(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("fz") / "f.yaml"
    p.write_bytes(data)
    try:
        load_mission(p)
    except ConfigError as exc:
        assert exc.issues
