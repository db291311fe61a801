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

nn:                                     # not given by the thesis: our choice, see docs/controllers.md
  gamma: [1.0, 1.0, 0.11]               # [1/(m^2 s)], per-second form; gamma_z = gamma_x / 3^2
  activation: tanh                      # eq. 3.21 (sigmoid: eq. 3.22)
  a: 1.0
  alpha_min: [0.05, 0.05, 0.5]
  alpha_max: [3.0, 3.0, 5.0]
  update: corrected                     # errata gradient; "printed" = eq. 3.25 as printed

attitude_reference:                     # phi_d, theta_d derivatives for eq. 3.10-3.11
  method: second_order                  # "filtered" = the thesis's N s/(s + N) block
  filter_n_rad_s: 100.0
  omega_n_rad_s: 12.0

pid:                                    # cascaded PID baseline, tuned by us (docs/controllers.md)
  pos_kp: [1.5, 1.5, 4.0]
  pos_ki: [0.3, 0.3, 1.0]
  pos_kd: [2.4, 2.4, 4.0]
  pos_i_limit: [5.0, 5.0, 5.0]
  pos_i_speed_gate: [0.05, 0.05, 0.05]
  att_kp: [150.0, 150.0, 40.0]
  att_ki: [0.0, 0.0, 0.0]
  att_kd: [20.0, 20.0, 10.0]
  att_i_limit: [0.2, 0.2, 0.2]

extra_gains:                            # controllers beyond the thesis (docs/beyond-thesis.md)
  se3:                                  # Lee et al. 2010; gains / m and / J (natural units)
    kp_xy: 2.0                          # product loop (PX4 owns the attitude): ~2 rad/s
    kp_z: 4.0
    kd_xy: 2.5
    kd_z: 3.5
    ki_xy: 0.5                          # integral of the position error (not in Lee et al.)
    ki_z: 1.5
    int_max_xy: 2.0
    int_max_z: 3.0
    kr_rp: 400.0
    kr_yaw: 100.0
    kw_rp: 40.0
    kw_yaw: 20.0
    tilt_max_deg: 30.0                  # a cone, and never beyond limits.tilt_max_deg - margin
    tilt_margin_deg: 0.5
    yaw_err_max_deg: 20.0               # yaw setpoint within 20 deg of the heading
  smc_nn_plus:                          # flags: 1 = on, 0 = off (the ablation switches them)
    alpha_xy: 1.0
    alpha_z: 1.5
    beta_xy: 1.5
    beta_z: 2.5
    ki_xy: 0.0
    ki_z: 0.0
    int_max_xy: 3.0
    int_max_z: 4.0
    ref_acc_xy: 1.0
    ref_acc_z: 2.5
    gamma_alpha_xy: 100.0
    gamma_alpha_z: 0.5
    gamma_beta_xy: 100.0
    gamma_beta_z: 4.0
    adapt_min: 0.5
    adapt_max: 2.0
    leak: 1.0
    nn_a: 1.0
    att_alpha_rp: 6.0
    att_beta_rp: 20.0
    att_phi_rp: 0.5
    att_alpha_yaw: 2.0                  # yaw 4 / 20 / 0.5 -> 2 / 4 / 1.0: U4 chattering 0.021 -> 0.008
    att_beta_yaw: 4.0
    att_phi_yaw: 1.0
    att_ref_omega: 20.0
    att_raw_angles: 1.0
    lag_filter_s: 0.0                   # lead-lag pole T_f [s]; 0 = pure lead (perfect state)
    int_band_m: 0.05                    # sigma pauses while |e| > 5 cm (a gust: no wind-up) ...
    int_hold_s: 1.5                     # ... for up to 1.5 s (a lasting wind is integrated)
    tilt_max_deg: 40.0                  # a cone: the true tilt, not |phi| and |theta| apart
    tilt_margin_deg: 0.5                # cone <= limits.tilt_max_deg - margin: the link never clamps
    predict_s: 0.15                     # state prediction horizon [s] (inner-loop lag + estimate delay)
    yaw_err_max_deg: 20.0               # yaw setpoint within 20 deg of the heading (no ground wind-up)
    vel_obs_omega: 3.0                  # velocity observer on the position estimate [rad/s] (0 = reported velocity)
    dob_omega: 3.0                      # disturbance observer (3rd state), triple pole [rad/s]
    dob_omega_z: 0.0                    # z observer pole [rad/s], 0 = dob_omega (5: worse in process)
    dob_max: 3.0                        # |estimated disturbance| bound [m/s^2]
    thrust_adapt_rate: 1.0               # thrust effectiveness rho learned from the vertical disturbance [1/s]
    drag_gamma: 0.0                     # online linear-drag coefficient (eq. 3.2 -C_d/m x') learning rate
    drag_max: 2.0                       # its bound [1/s]
    vert_acc_min_g: 0.5                 # o_z + g >= 0.5 g: no near-free-fall tilt swings
    use_integral: 1.0
    use_beta_nn: 1.0
    use_alpha_nn: 1.0
    use_smooth_ref: 1.0
    use_boundary_layer: 1.0
    use_antiwindup: 1.0
    use_lag_comp: 1.0
