# The paper's classification set: five fluids, ~30 videos each (148 in the paper).
# Interleaved order spreads slow drifts (lighting, temperature) over all classes.
name: classification-5-fluids
description: >
  Water (1 cP), coffee (1-10 cP), oil (25-30 cP), mango juice (55-75 cP) and dish soap
  (300-1000 cP) in 200 mL bottles at 20 °C; 60 N grasp, 0.30 m minimum-jerk push.
seed: 2024
repetitions: 30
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
  - name: water
    fluid: water
    temperature_c: 20
  - name: coffee
    fluid: coffee
    temperature_c: 20
  - name: oil
    fluid: oil
    temperature_c: 20
  - name: mango_juice
    fluid: mango_juice
    temperature_c: 20
  - name: dish_soap
    fluid: dish_soap
    temperature_c: 20
