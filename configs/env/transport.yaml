# The Long-HOT transport task (docs/task.md §3-5).
# Loaded with longhot_mjx.env.config.load_env_config(path, overrides);
# the defaults of longhot_mjx/env/config.py (EnvConfig) are the same numbers, so this file documents them
# and is the place to tune. A change here must be recorded in the results it affects.

# K targets per episode (1..8; the ablation uses up to 8).
num_objects: 4
# T: episode length in steps.
max_steps: 2500
# FORWARD moves this far (m); TURN_LEFT / TURN_RIGHT turn this much (degrees).
forward_step: 0.25
turn_degrees: 30.0
# R: PICKUP and DROP act on objects / the goal within this planar distance of the agent (m).
pickup_radius: 1.5
# Targets held at once without the container.
hand_capacity: 2
# Supplement variant: a PICKUP with nothing pickable within R ends the episode.
early_termination: false
# Egocentric RGB-D: square image size (64 or 128 for training, 256 as the paper) and depth clip (m).
resolution: 64
max_depth: 5.0
# Top-down ground-truth map for the OracleMap agents: none, occ or occ_obj; cells per side; extent (m).
oracle_map: none
map_size: 64
map_extent: 10.0
# "mjx" (mjx.kinematics + mjx.collision on the MJCF template, each world's boxes as data) or "analytic"
# (the same disc-box test written directly in JAX: equal results, tested; about 1.1x faster on an H100).
collision: mjx
# Render RGB-D inside the step (off for privileged agents and rule tests).
render: true
reward:
  # Success bonus (all K delivered) and first pick of each target (docs/task.md §5; MultiON's success value).
  success: 3.0
  pick: 1.0
  # Each target delivered at the goal.
  goal: 3.0
  # A blocked FORWARD, and every step (MultiON's slack).
  collision: -0.01
  slack: -0.01
  # r_fpd: a PICKUP or DROP that changes nothing (nothing pickable within R, a forbidden candidate, or
  # empty hands). 0.0 leaves the term out.
  fpd: 0.0
  # Scales of the geodesic shaping terms r_d2o and r_d2g (1.0 = metres of decrease).
  d2o: 1.0
  d2g: 1.0
