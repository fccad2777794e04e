# The paper's regression set: eight glycerol-water solutions, 232 videos (~29 each).
# The paper's labels (1.01 ... 234.6 cP) are glycerol viscosities by WEIGHT fraction at
# 20 °C (Cheng 2008 with the Volk & Kähler 2018 density correction), although the paper
# writes vol %: the basis here is wt.
name: regression-glycerol-8
description: >
  Glycerol-water 0, 20, 30, 40, 50, 60, 70 and 90 wt % at 20 °C in 200 mL bottles;
  60 N grasp, 0.30 m minimum-jerk push.
seed: 2025
repetitions: 29
order: interleaved

motion:
  start_position_m: [0.31, 0.0, 0.49]   # frankapy home; the simulated lab starts here too
  grasp_width_m: 0.0
  grasp_force_n: 60.0
  grasp_speed_m_s: 0.1
  open_width_m: 0.08
  push_displacement_m: [0.30, 0.0, 0.0]
  push_duration_s: 1.1
  profile: minimum_jerk
  pre_roll_s: 0.5
  settle_s: 5.5
  return_to_start: true
  return_duration_s: 1.5

camera:
  fps: 30
  width_px: 1920
  height_px: 1440
  jpeg_quality: 90
  exposure: fixed

samples:
  - name: glycerol_0wt
    fluid: glycerol
    concentration_percent: 0
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_20wt
    fluid: glycerol
    concentration_percent: 20
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_30wt
    fluid: glycerol
    concentration_percent: 30
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_40wt
    fluid: glycerol
    concentration_percent: 40
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_50wt
    fluid: glycerol
    concentration_percent: 50
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_60wt
    fluid: glycerol
    concentration_percent: 60
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_70wt
    fluid: glycerol
    concentration_percent: 70
    concentration_basis: wt
    temperature_c: 20
  - name: glycerol_90wt
    fluid: glycerol
    concentration_percent: 90
    concentration_basis: wt
    temperature_c: 20
