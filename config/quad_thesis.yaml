# The thesis quadcopter (Table 4.1), the Quad-Sim motor model, Table 4.2 gains.
# Units: rotor speeds in rpm, so C_T is N/rpm^2 and C_H is N m/rpm^2 (see
# docs/thesis-deviations.md: Table 4.1 prints "rad^-2", which cannot be right).
name: quad_thesis

airframe:
  mass_kg: 1.023
  inertia_kg_m2: [0.0095, 0.0095, 0.0186]
  rotor_inertia_kg_m2: 3.7882e-06     # J_m
  c_t_n_per_rpm2: 1.4865e-07          # C_T
  c_h_nm_per_rpm2: 2.9250e-09         # C_H
  arm_length_m: 0.2223                # l
  gravity_m_s2: 9.81
  drag_force_n_s_m: [0.0, 0.0, 0.0]   # C_dx, C_dy, C_dz (eq. 2.26), not given: 0
  drag_torque_n_m_s: [0.0, 0.0, 0.0]  # C_ax, C_ay, C_az (eq. 2.26), not given: 0
  geometry: plus                       # rotors 1 and 3 counter-clockwise
  motor:
    c_r_rpm_per_pct: 80.584            # Omega = C_R * throttle% + omega_b
    omega_b_rpm: 976.2
    time_constant_s: 0.076             # T_m

limits:
  tilt_max_deg: 12.0                   # thesis section 5.2
  thrust_min_frac: 0.0
  thrust_max_frac: 1.0

smc:                                    # Table 4.2
  x: {alpha: 0.2, beta: 2.2}
  y: {alpha: 0.22, beta: 2.2}
  z: {alpha: 1.3, beta: 14.8}
  phi: {alpha: 1.9, beta: 97.0}
  theta: {alpha: 1.8, beta: 97.0}
  psi: {alpha: 3.0, beta: 50.0}

nn:                                     # not given by the thesis: our choice, see docs
  gamma: [1.0, 1.0, 0.0]
  activation: tanh
  a: 1.0
  alpha_min: [0.05, 0.05, 0.5]
  alpha_max: [3.0, 3.0, 5.0]
  update: corrected

attitude_reference:
  method: second_order
  filter_n_rad_s: 100.0
  omega_n_rad_s: 12.0

pid:
  pos_kp: [1.2, 1.2, 4.0]
  pos_ki: [0.05, 0.05, 1.0]
  pos_kd: [1.6, 1.6, 3.5]
  att_kp: [150.0, 150.0, 40.0]
  att_ki: [0.0, 0.0, 0.0]
  att_kd: [20.0, 20.0, 10.0]
