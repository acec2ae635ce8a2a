!!python/object/apply:collections.OrderedDict
- - - algo
    - sac
  - - conf_file
    - /work/runs_repo/zoo_hyperparams/sac.yml
  - - device
    - auto
  - - env
    - DMC-pendulum-swingup-v0
  - - env_kwargs
    - null
  - - eval_env_kwargs
    - null
  - - eval_episodes
    - 10
  - - eval_freq
    - 5000
  - - gym_packages
    - []
  - - hyperparams
    - batch_size: 256
      buffer_size: 50000
      ent_coef: auto
      gamma: 0.99
      learning_rate: 0.0003
      learning_starts: 1000
      n_steps: 1
      policy_kwargs: dict(net_arch=[256, 256])
      replay_buffer_kwargs: dict(n_steps=1, gamma=0.99)
      target_update_interval: 1
      tau: 0.005
      train_freq: 2
  - - log_folder
    - /work/runs_repo/benchmarks/runs/dmc_pendulum_pilot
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
    - 50000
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
    - 300
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - /work/runs_repo/benchmarks/runs/dmc_pendulum_pilot/tb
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
