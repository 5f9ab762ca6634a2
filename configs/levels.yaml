# Long-HOT task levels (paper Table 1, docs/task.md §2). All distances are geodesic, in metres.
#   goal_range:   [low, high] distance of every target, the container and the start from the goal
#   obj_dist_min: every target is at least this far from every other target
#   obj_dist_max: every target is at most this far from at least one other target
default:
  goal_range: [2.0, 15.0]
  obj_dist_min: 2.0
  obj_dist_max: 10.0
hard:
  goal_range: [5.0, 20.0]
  obj_dist_min: 5.0
  obj_dist_max: 20.0
harder:
  goal_range: [5.0, 30.0]
  obj_dist_min: 5.0
  obj_dist_max: 30.0
