!!python/object/apply:collections.OrderedDict
- - - algo
    - hpg_td3
  - - conf_file
    - /work/main/zoo_hyperparams/hpg_td3.yml
  - - device
    - auto
  - - env
    - DMC-cartpole-swingup-v0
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
    - abstract_critic_update: after
      abstract_side: false
      abstract_target_noise: abstract
      actor_loss_noise: false
      augment_images: false
      batch_size: 256
      buffer_size: 20000
      defaults: authors
      delayed_updates_at_first_step: true
      detach_abstract_critic_inputs: true
      exploration_noise_final: 0.1
      exploration_noise_initial: 1.0
      exploration_noise_steps: 100000
      gamma: 0.99
      lax_distance: authors
      lax_transition_weight: discount
      learning_rate: 0.0001
      learning_starts: 2000
      model_targets: n_step
      n_steps: 3
      policy_kwargs: dict(net_arch=[256, 256], n_critics=1, abstract_state_dim=50,
        abstract_action_dim=50, homomorphism_net_arch=[256, 256], transition_sigma='sigmoid',
        weight_init='orthogonal')
      target_actor: true
      target_encoder: false
      target_noise_clip: 0.3
      target_policy_noise: null
      tau: 0.01
      uniform_warmup: true
  - - log_folder
    - /work/main/benchmarks/runs/pilot_cartpole_authors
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
    - 903
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - /work/main/benchmarks/runs/pilot_cartpole_authors/tb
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
