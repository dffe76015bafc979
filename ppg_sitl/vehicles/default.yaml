name: default
description: Manned paraglider of Ochi & Watanabe (2011), calibrated to the published trim, Table 1 and Appendix 2 by `ppg-sitl calibrate`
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
    xx: 87.97264906645667
    yy: 20.095812280937604
    zz: 96.15181829063597
    xz: -0.4907822266921767
  payload_inertia:
    xx: 3.4491374239897232
    yy: 19.0770399625091
    zz: 3.8592010493943483
    xz: 0.0
  enclosed_air_volume_m3: 20.97678030520511
apparent_mass:
  model: lissaman_brown
  scale_translation:
  - 0.22267074600143894
  - 11.956075485938664
  - 0.9090346477615485
  scale_rotation:
  - 0.34729972107061413
  - 6.007937613333049
  - 0.9293208110029676
aerodynamics:
  C_L0: -0.12369776843257481
  C_L_alpha: 2.615736931248475
  C_L_alphadot: 4.869902976869582
  C_L_q: 3.413080865711038
  C_L_de: 2.624282538132395
  C_D0: 0.04607579224409933
  C_D_alpha2: 0.819267139081297
  C_D_de: 1.0695915035618933
  C_Y_beta: -0.010285801733390863
  C_Y_p: -0.04658505142894503
  C_Y_r: 0.07902881072677934
  C_Y_dr: 0.004810285444197053
  C_l_beta: 0.025853170750917805
  C_l_p: -0.011095704189706743
  C_l_r: -0.030377925030771087
  C_l_dr: 0.01286553773411741
  C_m0: -0.23020277288877936
  C_m_alpha: 0.1839174726341957
  C_m_q: -0.6456543971094255
  C_m_de: 0.33271898248213905
  C_n_beta: 1.5697195528875467
  C_n_p: -1.9373099679373016
  C_n_r: -1.5562077467678772
  C_n_dr: 3.499040824431832
  payload_drag_area_m2: 0.39883759956420406
  alpha_min_deg: -5.0
  alpha_max_deg: 40.0
joints:
  k: 0.10632394104724036
  c: 1.1743285112672726
  k_m: 0.0036123715746292848
  c_m: 119.05802039974537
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
