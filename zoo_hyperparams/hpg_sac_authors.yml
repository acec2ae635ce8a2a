# HomomorphicSAC as the authors released it (`defaults="authors"`, HomomorphicSAC.default_tables['authors']):
# agents/stochastic_hpg.py with cfgs/agent/stochastichpg.yaml and cfgs/config.yaml, update for update
# (benchmarks/check_authors_reference.py --algo hpg_sac). Use:
#   sb3-hpg train --algo hpg_sac --env ENV_ID -conf zoo_hyperparams/hpg_sac_authors.yml
# Each entry sets only what the table does not: the budget (their task configs: 1.1M frames = 550k agent steps at
# action repeat 2; 3D Mountain Car and the Rotate Suite have no config of theirs here: the package's budgets), the
# policy, and their per-task overrides (walker: n-step 1, batch 512; quadruped run: replay 1e5). The table:
# lr 1e-4, batch 256, replay 1e6, 2000 uniform random steps (no noise), 3-step returns, tau 0.01, actors and targets
# every 2nd update from the first, initial temperature 0.01 (lr 0.1, alpha-form loss, Adam defaults), a Polyak
# target actor (TD target and lifting samples), the lifting loss at weight 100 averaged over |A_bar| with K = 100,
# moving pi_bar only (their released default: the acting policy is SAC plus auxiliary losses, a defect of their code;
# `-params lift_to:"'both'"` gives the paper's algorithm 1), pi_bar stepped after alpha, the abstract critic as its
# own step, their lax distance, sigmoid SD of tau_bar, n-step model targets weighted by gamma^n, tanh log-SD in
# [-10, 2], orthogonal init (each actor's mean and log-SD layers one orthogonal matrix), 50-d abstract state, |A|-d
# abstract action, [256, 256] everywhere, no target encoder, no augmentation (stochastichpg.yaml's use_aug: false;
# `-params augment_images:True` gives stochastichpg_aug.yaml).

DMC-cartpole-balance-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-cartpole-balance_sparse-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-cartpole-swingup-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-cartpole-swingup_sparse-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-cheetah-run-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-ball_in_cup-catch-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-finger-spin-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-finger-turn_easy-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-hopper-stand-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-hopper-hop-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-pendulum-swingup-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-quadruped-walk-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-quadruped-run-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
  buffer_size: 100000
DMC-reacher-easy-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
DMC-walker-stand-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
DMC-walker-walk-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
DMC-walker-run-pixels-v0:
  n_timesteps: 550000
  policy: CnnPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
DMC-cartpole-balance-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-cartpole-balance_sparse-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-cartpole-swingup-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-cartpole-swingup_sparse-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-cheetah-run-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-ball_in_cup-catch-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-finger-spin-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-finger-turn_easy-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-hopper-stand-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-hopper-hop-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-pendulum-swingup-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-quadruped-walk-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-quadruped-run-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
  buffer_size: 100000
DMC-reacher-easy-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
DMC-walker-stand-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
DMC-walker-walk-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
DMC-walker-run-v0:
  n_timesteps: 550000
  policy: MlpPolicy
  defaults: authors
  n_steps: 1
  batch_size: 512
Rotate-box-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-box-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-box-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-cylinder-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-cylinder-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-cylinder-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-capsule-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-capsule-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-capsule-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-ellipsoid-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-ellipsoid-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
Rotate-ellipsoid-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
MountainCar3D-v0:
  n_timesteps: 100000
  policy: MlpPolicy
  defaults: authors
MountainCar3D-pixels-v0:
  n_timesteps: 100000
  policy: CnnPolicy
  defaults: authors
