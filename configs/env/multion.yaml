# MultiON m-ON (3-ON) on the procedural apartments (docs/task.md §9).
# Loaded with longhot_mjx.env.multion.load_multion_config(path, overrides); the defaults of
# longhot_mjx/env/multion.py (MultiONConfig) are the same numbers, so this file documents them and is the
# place to tune. A change here must be recorded in the results it affects.

# m: targets to find in order (3 for 3-ON; 1..8, one per palette colour).
num_objects: 3
# T: episode length in steps (MultiON's MAX_EPISODE_STEPS).
max_steps: 2500
# FORWARD moves this far (m); TURN_LEFT / TURN_RIGHT turn this much (degrees): the transport motion.
forward_step: 0.25
turn_degrees: 30.0
# FOUND finds the current target within this distance of it (m, MultiON's SUCCESS_DISTANCE), measured
# as "geodesic" (the target's distance field, as MultiON's distance to the goal point) or "planar".
success_distance: 1.5
success_measure: geodesic
# Egocentric RGB-D: square image size and depth clip (m).
resolution: 64
max_depth: 5.0
# Top-down ground-truth map for the OracleMap agents: none, occ or occ_obj; cells per side; extent (m).
oracle_map: none
map_size: 64
map_extent: 10.0
# "analytic" (exact disc-box test) or "mjx" (mjx.collision on the MJCF template): equal results.
collision: analytic
# Render RGB-D inside the step (off for the privileged scripted agent and rule tests).
render: true
reward:
  # MultiON's SUCCESS_REWARD (the last find) and SUBSUCCESS_REWARD (every other find).
  success: 3.0
  found: 3.0
  # MultiON's FALSE_FOUND_PENALTY is off by default (its value when on: 2.5, i.e. false_found: -2.5).
  false_found: 0.0
  # MultiON's SLACK_REWARD, every step.
  slack: -0.01
  # Scale of the decrease of the geodesic distance to the current target (1.0 = metres).
  distance: 1.0
