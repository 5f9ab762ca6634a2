# Recipe sweep of the NoMap agent (python bench/sweep_train.py --sweep configs/sweeps/recipe_nomap.yaml ...):
# how much optimisation per sample, the learning-rate schedule and r_fpd, at 20M env steps each.
base: configs/train/nomap.yaml
common: [total_env_steps=20000000]
variants:
  # nomap.yaml as shipped: 2 epochs x 16 minibatches of 128 worlds, lr and clip annealed to 0.
  base: []
  # Constant lr and clip; 64 minibatches of 32 worlds (4x the Adam steps per update).
  const_mb64: [anneal_lr=false, anneal_clip=false, num_minibatches=64]
  const_mb64_ep4: [anneal_lr=false, anneal_clip=false, num_minibatches=64, update_epochs=4]
  # 32-step rollouts: 4x the updates, each on fresher data.
  const_t32_ep4: [anneal_lr=false, anneal_clip=false, num_steps=32, num_minibatches=16, update_epochs=4]
  # r_fpd, a PICKUP or DROP that changes nothing.
  const_mb64_fpd05:
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - env_overrides=[resolution=64, render=true, oracle_map=none, collision=analytic, reward.fpd=-0.05]
  const_mb64_fpd25:
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - env_overrides=[resolution=64, render=true, oracle_map=none, collision=analytic, reward.fpd=-0.25]
  # The recipe at the paper-comparable 40M env steps (the shipped checkpoints/nomap candidate).
  const_mb64_fpd05_40m:
    - total_env_steps=40000000
    - anneal_lr=false
    - anneal_clip=false
    - num_minibatches=64
    - env_overrides=[resolution=64, render=true, oracle_map=none, collision=analytic, reward.fpd=-0.05]
