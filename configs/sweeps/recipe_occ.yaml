# Recipe of the OracleMap (Occ) agent (python bench/sweep_train.py --sweep configs/sweeps/recipe_occ.yaml ...):
# the Occ+Obj sweep's recipe on the occupancy map alone: a 32-cell map over the same 10 m (0.31 m cells),
# constant lr and clip, 64 minibatches, r_fpd -0.05, 40M env steps.
base: configs/train/oraclemap_occ.yaml
common: [total_env_steps=40000000, grad_microbatches=1]
variants:
  map32_const_mb64_fpd05:
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - env_overrides=[resolution=64, render=true, oracle_map=occ, map_size=32, collision=analytic, reward.fpd=-0.05]
