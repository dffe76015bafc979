# written by `ppg-sitl calibrate` from default.yaml
name: default
description: Manned paraglider of Ochi & Watanabe (2011), calibrated to the published trim, Table 1 and
  Appendix 2 by `ppg-sitl calibrate`
geometry:
  span_m: 9.95
  chord_m: 3.05
  thickness_ratio: 0.15
  arc_height_m: 1.5
  l_c_m: 6.52
  l_p_m: 0.332
  b_p_m: 0.45
mass:
  canopy_kg: 6.4
  payload_kg: 93.0
  canopy_inertia:
    xx: 108.08466459295458
    yy: 42.4220320358942
    zz: 113.92903151244514
    xz: -12.068289540594801
  payload_inertia:
    xx: 5.633395456506499
    yy: 19.440900407438424
    zz: 4.3333928110544315
    xz: 0.0
  enclosed_air_volume_m3: 20.252670574296662
apparent_mass:
  model: lissaman_brown
  scale_translation:
  - 0.9233306729807333
  - 12.404292165570554
  - 0.9137181896443769
  scale_rotation:
  - 0.30396573300802127
  - 5.320699183800088
  - 0.8866402271081792
aerodynamics:
  C_L0: -0.13049707849970754
  C_L_alpha: 2.6416032355063095
  C_L_alphadot: 4.987946186320247
  C_L_q: 3.413410274127494
  C_L_de: 2.636721453604715
  C_D0: 0.04660846794773223
  C_D_alpha2: 0.7997379971792121
  C_D_de: 1.0752957860842522
  C_Y_beta: -0.01138286118776407
  C_Y_p: -0.04312919744787317
  C_Y_r: 0.07884437554684895
  C_Y_dr: 0.00483442655713337
  C_l_beta: 0.15606630964328833
  C_l_p: -0.21155798356200586
  C_l_r: -0.19147807303544306
  C_l_dr: 0.3760571804089228
  C_m0: -0.23367791018952488
  C_m_alpha: 0.21965365273170248
  C_m_q: -0.6414018720473577
  C_m_de: 0.3376505623751024
  C_n_beta: 1.7687825592114474
  C_n_p: -2.235268939145111
  C_n_r: -1.7933643569490887
  C_n_dr: 4.034828465776833
  payload_drag_area_m2: 0.42362345933645246
  alpha_min_deg: -5.0
  alpha_max_deg: 40.0
joints:
  k: 0.12001052039351037
  c: 1.3209355917986174
  k_m: 5.364571326116613
  c_m: 121.38100938552819
brakes:
  max_deflection: 0.25
  rate_per_s: 1.0
motor:
  static_thrust_N: 400.0
  zero_thrust_airspeed_m_s: 25.0
  time_constant_s: 0.3
  prop_diameter_m: 1.25
  efficiency: 0.7
battery:
  cells: 12
  capacity_Ah: 40.0
  cell_full_V: 4.2
  cell_empty_V: 3.3
  internal_resistance_ohm: 0.02
  avionics_W: 10.0
sensors:
  imu_rate_hz: 200.0
  accel_noise_m_s2: 0.05
  accel_bias_m_s2: 0.05
  gyro_noise_rad_s: 0.002
  gyro_bias_rad_s: 0.001
  mag_noise_gauss: 0.002
  mag_field_gauss: 0.48
  mag_declination_deg: 0.0
  mag_inclination_deg: 50.0
  baro_noise_pa: 2.0
  diff_pressure_noise_pa: 0.5
  temperature_noise_K: 0.05
  gps_rate_hz: 5.0
  gps_latency_s: 0.1
  gps_fix_type: 3
  gps_satellites: 12
  gps_eph_m: 1.2
  gps_epv_m: 2.0
  gps_vel_noise_m_s: 0.1
simulation:
  physics_rate_hz: 400.0
