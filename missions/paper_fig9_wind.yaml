# The paper's scenario (paper_fig9.yaml) in 3 m/s of steady wind from the west (a crosswind
# before the turn, a tailwind after it) with moderate turbulence (Dryden sigma 1.5 m/s).
#   ppg-sitl fly missions/paper_fig9_wind.yaml --report out/fig9-wind [--seed N]
name: paper_fig9_wind
mission: paper_fig9.yaml
wind:
  speed_m_s: 3.0
  from_deg: 270.0
  turbulence_m_s: 1.5
