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

    # no max_episode_steps (TimeLimit): every env ends its own episodes at its configured horizon (truncated,
    # reason "horizon"), so gymnasium.make(id, horizon=250) runs 250 steps; a registered limit (the preset's
    # horizon) truncated such an episode at 200 with reason "running", and make_vec's vector env likewise
    for env_id in ENV_IDS:
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point="tissue_env.envs.therapy_env:make_registered",
                           vector_entry_point="tissue_env.envs.vector_env:make_vector", kwargs={"preset": env_id})


_register()
