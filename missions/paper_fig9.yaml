# The paper's closed-loop scenario (Ochi & Watanabe 2011, section 4.3, figure 9):
# from the steady glide (u_c = 9.22 m/s, heading 0 deg) to level powered flight,
# holding 0 m altitude change, 8 m/s forward speed (the canopy's body-axis u_c)
# and a 90 deg heading change to the right, all commanded at once.
#
#   ppg-sitl fly missions/paper_fig9.yaml --report out/fig9
#   ppg-sitl fly missions/paper_fig9.yaml --wind 3,270,1 --report out/fig9-wind
#
# fly starts the vehicle in its trimmed glide (MANUAL without RC: brakes released, motor off), lets it
# settle for settle_s, arms, then sends DO_CHANGE_SPEED(forward_speed_m_s) and DO_REPOSITION
# (GUIDED, direct-to) to a point leg_m away on the new heading at the start altitude +
# alt_change_m: the altitude, speed and heading loops see the three steps at the same instant.
# The report (truth CSV at the physics rate) gives altitude_undershoot_m, final_thrust_N
# (against trim --forward-speed 8 at the altitude held, trim_thrust_N), final_speed_m_s
# (u_c from the true state), final_heading_deg and alt_msl_m.
name: paper_fig9
home: [47.397742, 8.545594, 488.0, 0.0]   # lat, lon, ground MSL, start heading (deg)
start:
  agl_m: 150.0
  disarmed: true
wind:
  speed_m_s: 0.0
  from_deg: 0.0
  turbulence_m_s: 0.0
scenario:
  kind: step
  settle_s: 5.0             # glide before the step
  alt_change_m: 0.0         # reference altitude change
  forward_speed_m_s: 8.0    # reference u_c
  heading_change_deg: 90.0  # to the right
  duration_s: 60.0          # flown after the step
  final_window_s: 5.0       # final_* figures: means over the last 5 s
  leg_m: 20000.0            # the GUIDED point on the new heading (far: the bearing is the heading)
