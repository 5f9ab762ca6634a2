# Object-nav task of HTP's object-navigation policy (paper §3.1.4, docs/task.md §3 and §7).
# Loaded with longhot_mjx.config.load_config(ObjectNavConfig, path); the defaults of
# longhot_mjx/env/objectnav.py are the same numbers, so this file documents them and is the place to tune.

# d_th (m): the episode succeeds when the agent is this close to the target object.
success_distance: 1.0
# "planar" (distance of centres, like the pickup rule) or "geodesic" (the target's distance field).
success_measure: planar
# Episode length. Start-object geodesic distances of the default level stay under ~30 m (about 120
# FORWARD steps plus turns); 500 steps leave room to look around and recover from collisions.
max_steps: 500
# Egocentric RGB-D: square image size and depth clip (m).
resolution: 64
max_depth: 5.0
# Render RGB-D inside the step (off only for fast rule tests).
render: true
# "analytic" (exact disc-box test) or "mjx" (mjx.collision on the MJCF template).
collision: analytic
reward:
  # r_obj: bonus for reaching the target (MultiON's success reward, as docs/task.md §5's r_success).
  obj: 3.0
  # r_slack: every step (MultiON).
  slack: -0.01
  # r_collision: a blocked FORWARD.
  collision: -0.01
  # Scale of r_d2o, the decrease of the geodesic distance to the target (1.0 = metres).
  d2o: 1.0
