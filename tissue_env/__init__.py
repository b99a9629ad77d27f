"""tissue_env: mechanics-based therapy control on a Self-Propelled Voronoi tissue.

``import tissue_env`` registers the Gymnasium ids in
``tissue_env.envs.ENV_IDS`` (``gymnasium.make("tissue_env/Therapy-v0")``, or
without the import ``gymnasium.make("tissue_env:tissue_env/Therapy-v0")``).
PettingZoo has no registry: :func:`make_parallel` is its door from the same ids.
"""
__version__ = "0.1.0"


def make_parallel(task_id="tissue_env/Therapy-v0", tumour=False, render_mode=None, fidelity="reference",
                  **overrides):
    """The PettingZoo (Parallel API) env of a registered id or preset name:
    ``TherapyParallelEnv(preset(task_id, fidelity, **overrides), tumour, render_mode)``
    (one ``clinician_<therapy>`` per therapy; ``tumour=True`` adds the adaptive
    tumour).  ``overrides``: any TherapyConfig field, as for ``gymnasium.make``.
    The ids with a discrete action or an image observation are refused (the
    clinicians dose through boxes and read the vector): pass ``action="box"``
    or ``observation="vector"`` to use their configuration.  AEC:
    ``pettingzoo.utils.conversions.parallel_to_aec(make_parallel(...))``.

    :param task_id: a registered id or preset name.
    :param tumour: add the adaptive ``tumour`` agent.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param fidelity: a level of :data:`tissue_env.envs.config.FIDELITY`.
    :param overrides: TherapyConfig fields.
    :returns: the :class:`~tissue_env.envs.TherapyParallelEnv`.
    :raises ValueError: for an unknown id or level, an invalid field, or a discrete action or image observation.
    """
    from .envs.parallel_env import TherapyParallelEnv
    from .envs.presets import preset

    return TherapyParallelEnv(preset(task_id, fidelity=fidelity, **overrides), tumour=tumour,
                              render_mode=render_mode)


def make_vec(id, num_envs=1, vectorization_mode=None, vector_kwargs=None, wrappers=None, **kwargs):
    """``gymnasium.make_vec`` whose ``vector_kwargs`` also reach the native vector env.

    Gymnasium passes a vector entry point its options only as plain keyword
    arguments and refuses ``vector_kwargs`` and ``wrappers`` for it.  Here,
    for the native env (the default for these ids), ``vector_kwargs`` (the
    vector env's own options: ``workers``, ``backend``, ``autoreset_mode``,
    ...) join the keyword arguments (TherapyConfig fields), a name in both
    refused; ``wrappers`` are refused with what to do instead (the native
    env steps :class:`TherapyEnv` itself in its lanes, so no per-env wrapper
    can sit between them): ``vectorization_mode="sync"`` or ``"async"``, for
    which every argument goes to ``gymnasium.make_vec`` unchanged, as it does
    for an id without a vector entry point.

    :param id: a registered id (or its ``EnvSpec``).
    :param num_envs: the number of envs.
    :param vectorization_mode: None or ``"vector_entry_point"`` (the native env), ``"sync"`` or ``"async"``.
    :param vector_kwargs: the vector env's own options.
    :param wrappers: per-env wrappers (refused for the native env).
    :param kwargs: TherapyConfig fields (and, for the native env, its options).
    :returns: the vector env.
    :raises ValueError: for wrappers on the native env, or an option given twice.
    """
    import gymnasium as gym
    from gymnasium.envs.registration import VectorizeMode

    spec = id if isinstance(id, gym.envs.registration.EnvSpec) else gym.spec(id)
    native = spec.vector_entry_point is not None and (
        vectorization_mode is None or VectorizeMode(vectorization_mode) is VectorizeMode.VECTOR_ENTRY_POINT)
    if not native:
        return gym.make_vec(id, num_envs, vectorization_mode, vector_kwargs, wrappers, **kwargs)
    if wrappers:
        raise ValueError(f"wrappers = {wrappers!r}: the native vector env steps the envs itself in its lanes, so "
                         f"per-env wrappers cannot be applied; allowed: vectorization_mode='sync' or 'async' "
                         f"(Gymnasium's vector envs wrap each env, and take vector_kwargs), or wrap the native "
                         f"vector env in gymnasium.wrappers.vector.*")
    vk = dict(vector_kwargs or {})
    both = sorted(set(vk) & set(kwargs))
    if both:
        raise ValueError(f"{both} given both in vector_kwargs and as keyword arguments; allowed: one of them")
    return gym.make_vec(id, num_envs, VectorizeMode.VECTOR_ENTRY_POINT, **kwargs, **vk)


def _register():
    try:
        import gymnasium
    except ImportError:  # the simulator alone does not need Gymnasium
        return
    from .envs import ENV_IDS, SIZE_IDS

    # no max_episode_steps (TimeLimit): every env ends its own episodes at its configured horizon (truncated,
    # reason "horizon"), so gymnasium.make(id, horizon=250) runs 250 steps; a registered limit (the preset's
    # horizon) truncated such an episode at 200 with reason "running", and make_vec's vector env likewise
    for env_id in (*ENV_IDS, *SIZE_IDS):
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point="tissue_env.envs.therapy_env:make_registered",
                           vector_entry_point="tissue_env.envs.vector_env:make_vector", kwargs={"preset": env_id})


_register()
