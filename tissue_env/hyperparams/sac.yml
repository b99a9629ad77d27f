# RL Zoo hyper-parameters: the tissue_env benchmark's SAC settings for every task id.
# Written by python -m tissue_env.training.rlzoo from tissue_env/training/zoo.py; do not edit by hand.
tissue_env/Therapy-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyCollateral-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyEasy-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyHidden-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyImage-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MultiInputPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyLiquid-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyResistance-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapySymmetric-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
tissue_env/TherapyToxicity-v0:
  batch_size: 128
  buffer_size: 100000
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gamma: 0.99
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 1000
  n_envs: 4
  n_timesteps: 30000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64])
  train_freq: 1
