# Recipe of ProjNeuralMap (python bench/sweep_train.py --sweep configs/sweeps/recipe_projneuralmap.yaml ...):
# the Occ+Obj recipe (constant lr and clip, 64 minibatches of 32 worlds, r_fpd -0.05); each minibatch's
# gradient in 2 slices of 16 worlds (the neural map's carry is large), 40M env steps.
base: configs/train/projneuralmap.yaml
common: [total_env_steps=40000000]
variants:
  const_mb64_fpd05:
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - grad_microbatches=2
    - env_overrides=[resolution=64, render=true, oracle_map=none, collision=analytic, reward.fpd=-0.05]
