# Recipe of HTP's object-nav policy (python bench/sweep_train.py --sweep configs/sweeps/recipe_objectnav.yaml
# ...): the Occ+Obj recipe's optimisation (constant lr and clip, 64 minibatches of 32 worlds) on the object-nav
# task, 40M env steps (its task has no PICKUP or DROP, so r_fpd does not apply).
base: configs/train/objectnav.yaml
common: [total_env_steps=40000000]
variants:
  const_mb64: [anneal_lr=false, anneal_clip=false, num_minibatches=64]
