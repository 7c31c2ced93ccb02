# The default scenario: three cans, the base on a seeded random smooth path (varying velocity),
# the roof camera at 3 Hz with a 200 ms delay. Every key is documented in
# mobitasc/experiments/scenario.py (strategy, top level), mobitasc/sim (sim) and
# mobitasc/estimation/config.py (estimator). Override any of them with --set key.path=value.
seed: 0
estimator_method: replay
time_limit: 120.0
sim:
  arrangement: arm_fixed
  path: random
  # Each episode starts the base (and its whole path) this far from the nominal start, drawn
  # uniformly from the seed: offsets of x and y (m, world) and of the heading (rad).
  start_pose:
    x_range: [-0.02, 0.02]
    y_range: [-0.02, 0.02]
    yaw_range: [-0.05, 0.05]
  scene:
    # Sliding friction of a can pressed down with 5 N: mu * 5 N = 1.25 N. Each xy search measures
    # its sliding level first; contact is a rise of contact_force_xy (2 N) above it.
    plate_friction: 0.25
    cans:
      friction: 0.25
      count: 3
      radius_range: [0.030, 0.040]
      height_range: [0.09, 0.13]
  camera:
    rate: 3.0
    delay_range: [0.2, 0.2]
strategy:
  contact_force_z: -4.0
  contact_force_xy: 2.0
  force_reference_z: -5.0
