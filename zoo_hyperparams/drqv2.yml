# DrQ-v2-style baseline (`--algo drqv2`, SB3's plain TD3 under its own name, logs in logs/drqv2/): TD3 +
# DrQ random shift (DrQv2Encoder augment_pad=4: +-4 px, replicated border, bilinear, on every training-mode
# forward) + n-step returns + the DrQ-v2 encoder + exploration SD linear(1.0 -> 0.1) over 1e5 steps, with the
# same shared settings as hpg_td3.yml (so hpg_td3 vs drqv2 isolates the homomorphism). Pixel tasks only (on
# state tasks there is nothing to augment: use td3.yml).
#
# Differences from the original DrQ-v2 (kept equal to the shared settings instead): updates every env step
# (DrQ-v2: every 2nd, use -params train_freq:2), actor every 2nd update (policy_delay 2), Polyak-averaged target
# encoder; SB3's encoder layout (actor and critic each own an encoder; DrQ-v2 shares one trained by the critic).
#
# Entries: the paper's 17 pixel dm-control tasks (DMC-*-pixels-v0), the Rotate Suite and 3D Mountain Car
# (pixels). Keys starting with "_" are not env ids: they hold the YAML anchors that the entries merge
# (`<<: *pixels`); an entry may override any key after the merge.
#
# Shared settings -- identical in hpg_td3.yml, hpg_sac.yml, td3.yml, sac.yml and drqv2.yml for every env id
# (tests/test_zoo_hyperparams.py checks it), the paper's table 3 (SPEC section 5):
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
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_class=DrQv2Encoder, features_extractor_kwargs=dict(features_dim=50, augment_pad=4))"
  # drqv2 only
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
