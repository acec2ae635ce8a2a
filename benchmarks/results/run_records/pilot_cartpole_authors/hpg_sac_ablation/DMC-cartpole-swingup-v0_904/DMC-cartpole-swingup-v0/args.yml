!!python/object/apply:collections.OrderedDict
- - - algo
    - hpg_sac
  - - conf_file
    - /work/main/zoo_hyperparams/hpg_sac.yml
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
    - abstract_actor_update: after
      abstract_critic_update: after
      abstract_side: false
      augment_images: false
      buffer_size: 20000
      critic_loss_scale: 1.0
      defaults: authors
      detach_abstract_critic_inputs: true
      ent_coef: auto_0.01
      ent_coef_betas: !!python/tuple
      - 0.9
      - 0.999
      ent_coef_learning_rate: 0.1
      lax_distance: authors
      lax_transition_weight: discount
      learning_rate: 0.0001
      lift_to: abstract
      lifting_coef: 100.0
      lifting_reduction: mean
      lifting_samples: 100
      model_targets: n_step
      n_steps: 3
      policy_delay: 2
      policy_kwargs: dict(net_arch=[256, 256], homomorphism_net_arch=[256, 256], abstract_state_dim=50,
        log_std_squash='tanh', log_std_bounds=(-10.0, 2.0), weight_init='orthogonal',
        transition_sigma='sigmoid')
      target_actor: true
      target_encoder: false
      target_update_interval: 2
      tau: 0.01
      temperature_loss: alpha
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
