# Two cameras in one episode: the smoke protocol's motion, filmed by the simulated lab's
# side camera and by a second one, the same side view from twice the distance (sim:wide).
# Records without hardware:
#   visclab record two-cameras --robot sim --camera sim --fast --yes --resolution 320x240
# --camera sets the first (primary) camera's backend; every further camera names its own.
# The primary camera keeps the one-camera topics (/camera/color, /camera/calibration,
# /camera/timing, /tf frame camera); camera "wide" gets /camera/wide/color,
# /camera/wide/calibration, /camera/wide/timing and the /tf frame camera_wide.
# `visclab build-dataset SESSION --camera wide` builds a dataset from the second camera.
name: two-cameras
description: The smoke protocol filmed by two simulated cameras (side, and wide from farther away).
seed: 0
repetitions: 2
order: blocked

motion:
  start_position_m: [0.31, 0.0, 0.49]
  grasp_width_m: 0.0
  grasp_force_n: 60.0
  grasp_speed_m_s: 0.1
  open_width_m: 0.08
  push_displacement_m: [0.30, 0.0, 0.0]
  push_duration_s: 1.1
  profile: minimum_jerk
  pre_roll_s: 0.5
  settle_s: 5.2                         # >= 150 frames / 30 fps + 0.1 s, for each camera
  return_to_start: true
  return_duration_s: 0.8

cameras:
  - name: side                          # the primary camera: --camera picks its backend
    fps: 30
    width_px: 1920
    height_px: 1440
    jpeg_quality: 90
    exposure: fixed
  - name: wide                          # a further camera names its own backend
    backend: sim:wide                   # the same side view from twice the distance
    fps: 30
    width_px: 960
    height_px: 720
    jpeg_quality: 90

samples:
  - name: water
    fluid: water
  - name: dish_soap
    fluid: dish_soap
