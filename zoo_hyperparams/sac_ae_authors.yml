# SACAE as the authors released it (`defaults="authors"`, SACAE.default_tables['authors']): their agent
# update for update (benchmarks/authors_reference_sac_ae.py). Use: `sb3-hpg train --algo sac_ae --env ENV_ID
# -conf zoo_hyperparams/sac_ae_authors.yml`. Each entry sets only what the table does not: the budget, the
# policy, the pixel encoder, and walker's n-step 1 / batch 512 (paper). The table: learning rate 1e-4, batch 256,
# replay 1e6, 2000 random steps, 3-step returns, temperature 0.01 (lr 0.1, Adam betas (0.5, 0.999), loss
# alpha (-log pi - H)), critic loss sum_j mse, no target encoder, tanh-squashed log-SD in [-10, 2], orthogonal
# init, [256, 256] everywhere, augmentation on pixels (their *_aug configs), and the algorithm's own rows
# (docs/differences.rst, "Baselines: DBC, DeepMDP, SAC-AE"). SAC-AE has no latent model, so the never-stepped
# model optimiser of their DBC and DeepMDP (not reproduced there) does not concern it.
DMC-cartpole-balance-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-cartpole-balance_sparse-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-cartpole-swingup-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-cartpole-swingup_sparse-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-cheetah-run-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-ball_in_cup-catch-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-finger-spin-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-finger-turn_easy-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-hopper-stand-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-hopper-hop-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-pendulum-swingup-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-quadruped-walk-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-quadruped-run-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-reacher-easy-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-walker-stand-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  batch_size: 512
  n_steps: 1
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-walker-walk-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  batch_size: 512
  n_steps: 1
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
DMC-walker-run-pixels-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  batch_size: 512
  n_steps: 1
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-box-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-box-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-box-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-cylinder-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-cylinder-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-cylinder-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-capsule-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-capsule-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-capsule-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-ellipsoid-easy-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-ellipsoid-medium-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
Rotate-ellipsoid-hard-v0:
  n_timesteps: 500000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
MountainCar3D-pixels-v0:
  n_timesteps: 100000
  policy: CnnPolicy
  defaults: authors
  policy_kwargs: dict(features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))
