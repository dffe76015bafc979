name: default
description: Initial guesses (geometry-based priors) from which `ppg-sitl calibrate` fits the default vehicle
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
  canopy_inertia: {xx: 60.0, yy: 8.0, zz: 62.0, xz: 0.0}
  payload_inertia: {xx: 10.0, yy: 10.0, zz: 5.0, xz: 0.0}
  enclosed_air_volume_m3: 9.7
apparent_mass:
  model: lissaman_brown
  scale_translation: [1.0, 1.0, 1.0]
  scale_rotation: [1.0, 1.0, 1.0]
aerodynamics:
  C_L0: -0.09
  C_L_alpha: 2.5
  C_L_alphadot: 0.0
  C_L_q: 0.0
  C_L_de: 0.3
  C_D0: 0.065
  C_D_alpha2: 0.5
  C_D_de: 0.2
  C_Y_beta: -0.2
  C_Y_p: 0.0
  C_Y_r: 0.0
  C_Y_dr: 0.0
  C_l_beta: -0.05
  C_l_p: -0.3
  C_l_r: 0.05
  C_l_dr: 0.0
  C_m0: 0.0
  C_m_alpha: -0.3
  C_m_q: -1.0
  C_m_de: 0.1
  C_n_beta: 0.05
  C_n_p: -0.05
  C_n_r: -0.2
  C_n_dr: 0.05
  payload_drag_area_m2: 0.4
joints:
  k: 0.3
  c: 5.0
  k_m: 50.0
  c_m: 20.0
