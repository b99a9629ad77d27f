# RL Zoo hyper-parameters: the tissue_env benchmark's RecurrentPPO settings for every task id.
# Written by python -m tissue_env.training.rlzoo from tissue_env/training/zoo.py; do not edit by hand.
tissue_env/Therapy-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyCollateral-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyDiscrete-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyEasy-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyHidden-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyImage-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MultiInputLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyLiquid-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyResistance-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapySymmetric-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
tissue_env/TherapyToxicity-v0:
  batch_size: 128
  callback:
  - tissue_env.training.TorchThreads
  - tissue_env.training.ScaleTrainingReward:
      scale: 0.1
  env_kwargs:
    fidelity: faster
    patients: train
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  n_envs: 4
  n_epochs: 10
  n_steps: 256
  n_timesteps: 60000.0
  policy: MlpLstmPolicy
  policy_kwargs: dict(net_arch=[64, 64], lstm_hidden_size=64)
