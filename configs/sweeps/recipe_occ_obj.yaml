# Recipe sweep of the OracleMap (Occ+Obj) agent (python bench/sweep_train.py --sweep
# configs/sweeps/recipe_occ_obj.yaml ...): a 32-cell map over the same 10 m (0.31 m cells), 40M env
# steps (its curve at 20M compares with the NoMap sweep's).
base: configs/train/oraclemap_occ_obj.yaml
common: [total_env_steps=40000000, grad_microbatches=1]
variants:
  map32_const_mb64_fpd05:
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - env_overrides=[resolution=64, render=true, oracle_map=occ_obj, map_size=32, collision=analytic, reward.fpd=-0.05]
