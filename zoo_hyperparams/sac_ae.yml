# SACAE (`--algo sac_ae`), a representation-learning baseline of the DHPG paper: rl-zoo3 hyper-parameters with
# the DHPG paper's shared settings (the paper ran every baseline with them). `sb3-hpg train --algo sac_ae --env ENV_ID`
# reads this file when no -conf is given.
#
# SACAE only: the deterministic decoder (one linear layer, four transposed 3x3 convolutions with 32 filters,
# stride 2 on the last), reconstruction of the 5-bit observation, L2 penalty on the latent (1e-6) and weight decay
# on the decoder (1e-7), as SAC-AE. Pixels only (no state entries). DrQ random shift (+-4 px) (built in;
# `-params augment_images:False` for the version without augmentation, as the paper's two versions).
# Where the original paper / code differs (encoder tau, learning rates, update rates...): docs/differences.rst,
# "Baselines: DBC, DeepMDP, SAC-AE".
#
# Entries: the env ids of hpg_td3.yml, pixels only.
# Keys starting with "_" are not env ids: they hold the YAML anchors that the entries merge (`<<: *pixels`); an
# entry may override any key after the merge.
#
# Shared settings -- identical in hpg_td3.yml, hpg_sac.yml, td3.yml, sac.yml, drqv2.yml, dbc.yml, deepmdp.yml and
# sac_ae.yml for every env id (tests/test_zoo_hyperparams.py checks it), the paper's table 3:
#   n_timesteps 500000 agent steps (= 1M frames at action repeat 2; 3D Mountain Car 100000: no paper value),
#   learning_rate 1e-4 (Adam, every optimiser), buffer_size 1e6, learning_starts 2000 (= 4000 seed frames),
#   batch_size 256, tau 0.01, gamma 0.99, one gradient step per env step, n-step return 3,
#   actor / critic hidden layers [256, 256]; pixels: DrQv2Encoder (features_dim 50) and
#   NStepFrameStackReplayBuffer (each frame stored once; the algorithm's default);
#   walker: n-step 1 and batch 512 (paper, as DrQ-v2).
# rl-zoo3 flags set the rest: evaluation as in the paper: --eval-freq 5000 --eval-episodes 10 (agent steps).
#
# Python objects: rl-zoo3 eval()s the strings policy_kwargs, replay_buffer_class and replay_buffer_kwargs (and
# -params / --env-kwargs values) in its own module namespace; `sb3-hpg` adds DrQv2Encoder,
# NStepFrameStackReplayBuffer, LinearNormalActionNoise, HomomorphicTD3, HomomorphicSAC, SACAE and sb3_hpg to it.

_pixels: &pixels
  # shared
  n_timesteps: 500000
  policy: CnnPolicy
  learning_rate: 0.0001
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  tau: 0.01
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  n_steps: 3
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))"
  # sac_ae only
  ent_coef: auto_0.01          # learned temperature, initial 0.01 (as hpg_sac.yml)
  ent_coef_learning_rate: 0.1  # temperature learning rate (as hpg_sac.yml)
  target_entropy: auto         # -|A|
  target_update_interval: 2    # target critic and target encoder every 2 critic updates
  policy_delay: 2              # the actor and the temperature every 2 critic updates
  decoder_latent_coef: 1.0e-6  # lambda_z, L2 penalty on the latent (SAC-AE)
  decoder_weight_decay: 1.0e-7 # lambda_theta, weight decay of the decoder (SAC-AE)

_walker_pixels: &walker_pixels
  <<: *pixels
  batch_size: 512
  n_steps: 1

# ---- dm-control, pixels: 9x84x84 (3 stacked RGB frames), action repeat 2 (the paper's 17 tasks)
DMC-cartpole-balance-pixels-v0: {<<: *pixels}
DMC-cartpole-balance_sparse-pixels-v0: {<<: *pixels}
DMC-cartpole-swingup-pixels-v0: {<<: *pixels}
DMC-cartpole-swingup_sparse-pixels-v0: {<<: *pixels}
DMC-cheetah-run-pixels-v0: {<<: *pixels}
DMC-ball_in_cup-catch-pixels-v0: {<<: *pixels}
DMC-finger-spin-pixels-v0: {<<: *pixels}
DMC-finger-turn_easy-pixels-v0: {<<: *pixels}
DMC-hopper-stand-pixels-v0: {<<: *pixels}
DMC-hopper-hop-pixels-v0: {<<: *pixels}
DMC-pendulum-swingup-pixels-v0: {<<: *pixels}
DMC-quadruped-walk-pixels-v0: {<<: *pixels}
DMC-quadruped-run-pixels-v0: {<<: *pixels}
DMC-reacher-easy-pixels-v0: {<<: *pixels}
DMC-walker-stand-pixels-v0: {<<: *walker_pixels}
DMC-walker-walk-pixels-v0: {<<: *walker_pixels}
DMC-walker-run-pixels-v0: {<<: *walker_pixels}

# ---- Rotate Suite (pixels, 1000 agent steps an episode; not a paper value: 500000 steps as dm-control)
Rotate-box-easy-v0: {<<: *pixels}
Rotate-box-medium-v0: {<<: *pixels}
Rotate-box-hard-v0: {<<: *pixels}
Rotate-cylinder-easy-v0: {<<: *pixels}
Rotate-cylinder-medium-v0: {<<: *pixels}
Rotate-cylinder-hard-v0: {<<: *pixels}
Rotate-capsule-easy-v0: {<<: *pixels}
Rotate-capsule-medium-v0: {<<: *pixels}
Rotate-capsule-hard-v0: {<<: *pixels}
Rotate-ellipsoid-easy-v0: {<<: *pixels}
Rotate-ellipsoid-medium-v0: {<<: *pixels}
Rotate-ellipsoid-hard-v0: {<<: *pixels}

# ---- 3D Mountain Car (1000 steps an episode, no action repeat; n_timesteps: this project's choice)
MountainCar3D-pixels-v0:
  <<: *pixels
  n_timesteps: 100000
