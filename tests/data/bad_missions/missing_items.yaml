version: 1
name: bad
frame: local_enu
defaults: {cruise_speed_m_s: 1.0}
