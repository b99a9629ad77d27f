"""tissue_env: mechanics-based therapy control on a Self-Propelled Voronoi tissue.

``import tissue_env`` registers the Gymnasium ids in
``tissue_env.envs.ENV_IDS`` (``gymnasium.make("tissue_env/Therapy-v0")``, or
without the import ``gymnasium.make("tissue_env:tissue_env/Therapy-v0")``).
"""
__version__ = "0.1.0"


def _register():
    try:
        import gymnasium
    except ImportError:  # the simulator alone does not need Gymnasium
        return
    from .envs import ENV_IDS
    from .envs.presets import preset

    for env_id, name in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        horizon = preset(name).horizon
        gymnasium.register(id=env_id, entry_point="tissue_env.envs.therapy_env:make_registered",
                           vector_entry_point="tissue_env.envs.vector_env:make_vector",
                           max_episode_steps=horizon, kwargs={"preset": env_id})


_register()
