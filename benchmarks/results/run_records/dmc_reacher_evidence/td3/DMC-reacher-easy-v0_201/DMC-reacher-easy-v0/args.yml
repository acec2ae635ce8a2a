!!python/object/apply:collections.OrderedDict
- - - algo
    - td3
  - - conf_file
    - /work/runs_repo/zoo_hyperparams/td3.yml
  - - device
    - auto
  - - env
    - DMC-reacher-easy-v0
  - - env_kwargs
    - null
  - - eval_env_kwargs
    - null
  - - eval_episodes
    - 10
  - - eval_freq
    - 2000
  - - gym_packages
    - []
  - - hyperparams
    - batch_size: 256
      buffer_size: 20000
      gamma: 0.99
      learning_rate: 0.001
      learning_starts: 1000
      n_steps: 1
      noise_std: 0.1
      noise_std_final: 0.1
      noise_type: linear-normal
      policy_delay: 2
      policy_kwargs: dict(net_arch=[256, 256])
      replay_buffer_kwargs: dict(n_steps=1, gamma=0.99)
      target_noise_clip: 0.5
      target_policy_noise: 0.2
      tau: 0.005
      train_freq: 2
  - - log_folder
    - /work/runs_repo/benchmarks/runs/dmc_reacher_evidence
  - - log_interval
    - -1
  - - max_total_trials
    - null
  - - n_eval_envs
    - 1
  - - n_evaluations
    - null
  - - n_jobs
    - 1
  - - n_startup_trials
    - 10
  - - n_timesteps
    - 20000
  - - n_trials
    - 500
  - - no_optim_plots
    - false
  - - num_threads
    - -1
  - - optimization_log_path
    - null
  - - optimize_hyperparameters
    - false
  - - progress
    - false
  - - pruner
    - median
  - - sampler
    - tpe
  - - save_freq
    - -1
  - - save_replay_buffer
    - false
  - - seed
    - 200
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - /work/runs_repo/benchmarks/runs/dmc_reacher_evidence/tb
  - - track
    - false
  - - trained_agent
    - ''
  - - trial_id
    - null
  - - truncate_last_trajectory
    - true
  - - uuid
    - false
  - - vec_env
    - dummy
  - - verbose
    - 1
  - - wandb_entity
    - null
  - - wandb_group
    - null
  - - wandb_project_name
    - sb3
  - - wandb_tags
    - []
