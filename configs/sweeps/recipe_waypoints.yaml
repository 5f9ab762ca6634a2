# Recipe of OracleMap-Waypoints (python bench/sweep_train.py --sweep configs/sweeps/recipe_waypoints.yaml ...):
# the Occ+Obj recipe (constant lr and clip, 64 minibatches of 32 worlds in one slice, r_fpd -0.05) over its
# high-level decisions: 5M decisions of t_k = 8 transport steps, 40M env steps.
base: configs/train/oraclemap_waypoints.yaml
common: [total_env_steps=5000000]
variants:
  # The first GPU run's settings (the train config has since moved to 512 worlds x 64 decisions and a
  # 32-cell map): 2,048 worlds x 128 decisions, the 64-cell map of the env_overrides below.
  const_mb64_fpd05:
    - num_envs=2048
    - num_steps=128
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - grad_microbatches=1
    - env_overrides=[render=false, oracle_map=occ_obj, collision=analytic, decision_steps=8, bin_range=5.0, arrive_distance=0.4, field_cells=80, field_iterations=160, reward.fpd=-0.05]
