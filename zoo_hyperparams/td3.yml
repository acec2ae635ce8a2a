# TD3 baseline (SB3's TD3, `--algo td3`) with the same shared settings as hpg_td3.yml: the comparison
# hpg_td3 vs td3 is a swap of --algo. `sb3-hpg train --algo td3 ...` reads this file when no -conf is given
# (plain `python -m rl_zoo3.train` cannot: the yaml uses the sb3-hpg names and noise_type linear-normal).
#
# TD3 only: no homomorphism, no abstract critic, no image augmentation (see drqv2.yml); n-step returns through
# NStepFrameStackReplayBuffer (replay_buffer_kwargs n_steps; also on states, so the replay is the same); the
# exploration noise schedule of hpg_td3 (noise_type linear-normal); SB3's encoder layout on pixels (actor and
# critic each own a DrQv2Encoder, trained by their own losses: share_features_extractor=False).
#
# Entries: the paper's 17 pixel dm-control tasks (DMC-*-pixels-v0), their state versions (DMC-*-v0), the
# Rotate Suite (pixels) and 3D Mountain Car (states and pixels). Keys starting with "_" are not env ids: they
# hold the YAML anchors that the entries merge (`<<: *pixels`); an entry may override any key after the merge.
#
# Shared settings -- identical in hpg_td3.yml, hpg_sac.yml, td3.yml, sac.yml and drqv2.yml for every env id
# (tests/test_zoo_hyperparams.py checks it), the paper's table 3:
#   n_timesteps 500000 agent steps (= 1M frames at action repeat 2; 3D Mountain Car 100000: no paper value),
#   learning_rate 1e-4 (Adam, every optimiser), buffer_size 1e6, learning_starts 2000 (= 4000 seed frames),
#   batch_size 256, tau 0.01, gamma 0.99, one gradient step per env step, n-step return 3,
#   actor / critic hidden layers [256, 256]; pixels: DrQv2Encoder (features_dim 50) and
#   NStepFrameStackReplayBuffer (each frame stored once; the algorithm's default for hpg_td3 / hpg_sac);
#   walker: n-step 1 and batch 512 (paper, as DrQ-v2).
# rl-zoo3 flags set the rest: evaluation as in the paper: --eval-freq 5000 --eval-episodes 10 (agent steps).
#
# Python objects: rl-zoo3 eval()s the strings policy_kwargs, replay_buffer_class and replay_buffer_kwargs (and
# -params / --env-kwargs values) in its own module namespace; `sb3-hpg` adds DrQv2Encoder,
# NStepFrameStackReplayBuffer, LinearNormalActionNoise, HomomorphicTD3, HomomorphicSAC and sb3_hpg to it.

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
  replay_buffer_class: NStepFrameStackReplayBuffer
  replay_buffer_kwargs: "dict(n_steps=3, gamma=0.99)"
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50))"
  # td3 only
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.3
  noise_type: linear-normal    # LinearNormalActionNoise: SD linear(1.0 -> 0.1) over 1e5 steps (sb3-hpg)
  noise_std: 1.0
  noise_std_final: 0.1
  noise_std_schedule_steps: 100000

_walker_pixels: &walker_pixels
  <<: *pixels
  batch_size: 512
  replay_buffer_kwargs: "dict(n_steps=1, gamma=0.99)"

_states: &states
  # shared
  n_timesteps: 500000
  policy: MlpPolicy
  learning_rate: 0.0001
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  tau: 0.01
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  replay_buffer_class: NStepFrameStackReplayBuffer
  replay_buffer_kwargs: "dict(n_steps=3, gamma=0.99)"
  policy_kwargs: "dict(net_arch=[256, 256])"
  # td3 only
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.3
  noise_type: linear-normal    # LinearNormalActionNoise: SD linear(1.0 -> 0.1) over 1e5 steps (sb3-hpg)
  noise_std: 1.0
  noise_std_final: 0.1
  noise_std_schedule_steps: 100000

_walker_states: &walker_states
  <<: *states
  batch_size: 512
  replay_buffer_kwargs: "dict(n_steps=1, gamma=0.99)"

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

# ---- dm-control, states: the same tasks with the flat proprioceptive observation
DMC-cartpole-balance-v0: {<<: *states}
DMC-cartpole-balance_sparse-v0: {<<: *states}
DMC-cartpole-swingup-v0: {<<: *states}
DMC-cartpole-swingup_sparse-v0: {<<: *states}
DMC-cheetah-run-v0: {<<: *states}
DMC-ball_in_cup-catch-v0: {<<: *states}
DMC-finger-spin-v0: {<<: *states}
DMC-finger-turn_easy-v0: {<<: *states}
DMC-hopper-stand-v0: {<<: *states}
DMC-hopper-hop-v0: {<<: *states}
DMC-pendulum-swingup-v0: {<<: *states}
DMC-quadruped-walk-v0: {<<: *states}
DMC-quadruped-run-v0: {<<: *states}
DMC-reacher-easy-v0: {<<: *states}
DMC-walker-stand-v0: {<<: *walker_states}
DMC-walker-walk-v0: {<<: *walker_states}
DMC-walker-run-v0: {<<: *walker_states}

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
MountainCar3D-v0:
  <<: *states
  n_timesteps: 100000
MountainCar3D-pixels-v0:
  <<: *pixels
  n_timesteps: 100000
