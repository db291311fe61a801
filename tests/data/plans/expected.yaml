# file -> expected import result (see README.md). Error lines omit the directory.
bad_json_trailing_comma.plan:
  errors:
  - 'bad_json_trailing_comma.plan:61:26: <root>: JSON syntax error: expected a key in double quotes'
  ok: false
duplicate_key.plan:
  errors:
  - 'duplicate_key.plan:19:9: <root>: JSON syntax error: duplicate key ''hoverSpeed'''
  ok: false
fence_polygon_two_vertices.plan:
  errors:
  - 'fence_polygon_two_vertices.plan:10:28: geoFence.polygons[0].polygon: fence polygon 0: expected at least 3 [lat_deg, lon_deg] vertices'
  ok: false
first_item_not_takeoff.plan:
  circles: 0
  commands: 0
  home_alt_m: 32.6
  items: 2
  ok: true
  polygons: 0
  rally: 0
  start: airborne
gripper_in_global_frame.plan:
  errors:
  - 'gripper_in_global_frame.plan:39:13: mission.items[1]: item 1 (DO_GRIPPER 211): command 211 must be in MAV_FRAME_MISSION (2), got frame 6 (PX4 answers MAV_MISSION_UNSUPPORTED)'
  ok: false
legacy_coordinate_item.plan:
  errors:
  - 'legacy_coordinate_item.plan:39:13: mission.items[1]: item 1 (NAV_WAYPOINT 16): legacy QGroundControl item format (a ''coordinate'' key); open the plan in QGroundControl and save it again'
  ok: false
legacy_mission_file.plan:
  errors:
  - 'legacy_mission_file.plan:2:17: fileType: legacy QGroundControl mission file (fileType ''Mission'', before QGC 3.2); open it in QGroundControl and save it as a .plan'
  ok: false
nav_delay_time_of_day.plan:
  errors:
  - 'nav_delay_time_of_day.plan:45:21: mission.items[1].params[0]: item 1 (NAV_DELAY 93): a delay [s] >= 0 is required; the time-of-day form (param1 = -1) is not supported'
  ok: false
null_home_altitude.plan:
  circles: 0
  commands: 0
  home_alt_m: null
  items: 3
  ok: true
  polygons: 0
  rally: 0
  start: ground
null_home_amsl_item.plan:
  errors:
  - 'null_home_amsl_item.plan:43:26: mission.items[1].frame: item 1 (NAV_WAYPOINT 16): altitude above mean sea level (frame 0) but plannedHomePosition has no altitude (null); use frame 3 (relative to home)
    or give the home altitude'
  ok: false
rally_bad_point.plan:
  errors:
  - 'rally_bad_point.plan:12:13: rallyPoints.points[0]: rally point 0: expected [lat_deg, lon_deg, alt_m above home]'
  ok: false
roi_location_in_mission_frame.plan:
  errors:
  - 'roi_location_in_mission_frame.plan:39:13: mission.items[1]: item 1 (DO_SET_ROI 201): command 201 with a location needs a global frame (0, 3, 5 or 6), got frame 2'
  ok: false
speed_above_max.plan:
  errors:
  - 'speed_above_max.plan:39:13: mission.items[1]: item 1 (DO_CHANGE_SPEED 178): speed 9 m/s is above the maximum; expected at most 5 m/s'
  ok: false
survey_fence_rally.plan:
  circles: 2
  commands: 11
  home_alt_m: 32.6
  items: 16
  ok: true
  polygons: 2
  rally: 2
  start: ground
terrain_frame.plan:
  errors:
  - 'terrain_frame.plan:62:26: mission.items[2].frame: item 2 (NAV_WAYPOINT 16): terrain-relative frame 10 (MAV_FRAME_GLOBAL_TERRAIN_ALT) is not supported; use altitudes above home (frame 3, QGC ''Relative'')'
  ok: false
unsupported_command.plan:
  errors:
  - 'unsupported_command.plan:60:28: mission.items[2].command: item 2 (NAV_LOITER_UNLIM 17): command not supported; supported: NAV_WAYPOINT 16, NAV_LOITER_TIME 19, NAV_RETURN_TO_LAUNCH 20, NAV_LAND 21,
    NAV_TAKEOFF 22, DO_CHANGE_SPEED 178, NAV_DELAY 93, DO_SET_ROI_LOCATION 195, DO_SET_ROI_NONE 197, DO_SET_ROI 201, DO_DIGICAM_CONTROL 203, DO_SET_CAM_TRIGG_DIST 206, DO_GRIPPER 211, DO_SET_CAM_TRIGG_INTERVAL
    214, IMAGE_START_CAPTURE 2000, IMAGE_STOP_CAPTURE 2001'
  ok: false
waypoint_in_exclusion.plan:
  errors:
  - 'waypoint_in_exclusion.plan:113:21: mission.items[1].params[4]: item 1 (NAV_WAYPOINT 16): waypoint inside exclusion fence geofence.circles[1]'
  ok: false
waypoint_outside_inclusion.plan:
  errors:
  - 'waypoint_outside_inclusion.plan:113:21: mission.items[1].params[4]: item 1 (NAV_WAYPOINT 16): waypoint outside every inclusion fence (geofence.polygons / geofence.circles)'
  ok: false
