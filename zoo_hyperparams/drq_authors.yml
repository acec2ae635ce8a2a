# DrQ as the authors' SAC agent (`defaults="authors"`, DrQ.default_tables['authors']): agents/sac.py with
# cfgs/agent/sac.yaml and cfgs/config.yaml, update for update (benchmarks/check_authors_reference.py --algo drq).
# Their SAC reads states only; on pixels the table is their encoder path of agents/stochastic_hpg.py around it
# (PixelEncoder trained by the critic, o_{t+n} through the same encoder without gradient). Use:
#   sb3-hpg train --algo drq --env ENV_ID -conf zoo_hyperparams/drq_authors.yml
# Each entry sets only what the table does not: the budget (their task configs: 1.1M frames = 550k agent steps at
# action repeat 2; 3D Mountain Car and the Rotate Suite: the package's budgets), the policy, and their per-task
# overrides (walker: n-step 1, batch 512; quadruped run: replay 1e5). The table: lr 1e-4, batch 256, replay 1e6,
# 2000 uniform random steps (no noise), 3-step returns, tau 0.01, actor and targets every 2nd update from the
# first, initial temperature 0.01 (lr 0.1, alpha-form loss, Adam betas (0.5, 0.999)), no target actor, the TD loss
# sum_j mse, tanh log-SD in [-10, 2], orthogonal init (the actor's mean and log-SD layers one orthogonal matrix),
# [256, 256], no target encoder, no augmentation (`-params augment_images:True` for DrQ's random shift).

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
