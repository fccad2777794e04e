# Smoke test: two samples x two repetitions with the shortest settle the processing
# allows (150 frames at 30 fps + margin). For trying the pipeline end to end, e.g.
#   visclab record protocols/smoke.yaml --robot sim --camera sim --fast --yes --resolution 320x240
name: smoke
description: Two contrasting fluids, two repetitions each, short episodes (~8 s).
seed: 0
repetitions: 2
order: blocked

motion:
  start_position_m: [0.31, 0.0, 0.49]   # frankapy home; the simulated lab starts here too
  grasp_width_m: 0.0                    # close until the fingers stop on the bottle
  grasp_force_n: 60.0
  grasp_speed_m_s: 0.1
  open_width_m: 0.08
  push_displacement_m: [0.30, 0.0, 0.0] # along the base +x axis
  push_duration_s: 1.1
  profile: minimum_jerk
  pre_roll_s: 0.5
  settle_s: 5.2                         # >= 150 frames / 30 fps + 0.1 s
  return_to_start: true
  return_duration_s: 0.8

camera:
  fps: 30
  width_px: 1920
  height_px: 1440
  jpeg_quality: 90
  exposure: fixed

samples:
  - name: water
    fluid: water
  - name: dish_soap
    fluid: dish_soap
