!!python/object/apply:collections.OrderedDict
- - - algo
    - hpg_sac
  - - conf_file
    - /work/runs_repo/zoo_hyperparams/hpg_sac.yml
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
    - abstract_policy: separate
      abstract_side: false
      batch_size: 256
      buffer_size: 20000
      defaults: states
      detach_abstract_critic_inputs: false
      ent_coef: auto_0.5
      ent_coef_learning_rate: null
      gamma: 0.99
      learning_rate: 0.0003
      learning_starts: 1000
      lifting_coef: 1.0
      lifting_samples: 10
      n_steps: 1
      policy_delay: 1
      policy_kwargs: dict(net_arch=[256, 256], abstract_state_dim=50)
      target_update_interval: 1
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
    - 205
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
