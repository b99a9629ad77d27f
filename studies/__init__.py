"""Studies and benchmarks: the paper's figures, the numerics and task
studies, the speed benchmarks, the leaderboard and the offline track's
drivers.  Not part of the installed package: they live in the repository
beside ``tissue_env/`` and are run from its root, each module one command,
``python -m studies.<job>.<name> [--help]``:

- ``studies.paper``: the paper's experiments (Figs. 2-5, the cellGPU check);
- ``studies.numerics``: work-precision, stability, flip cycling, the guard;
- ``studies.speed``: the simulator's, the env's and training's speed;
- ``studies.tasks``: whether each therapy task discriminates, fidelity, pictures;
- ``studies.benchmark``: the family choice, the leaderboard and its rliable aggregates;
- ``studies.offline``: the offline track's datasets, learners and evaluation.

A study has one shape: ``parse_args(argv)`` builds its command line with
:func:`tissue_env.cli.parser`, ``run_study(args)`` does the work and writes
its report with :mod:`studies.report`, and ``main(argv=None)`` is both.
docs/studies.md lists them all.  This is the top layer: it imports the
package (``tissue_env``, ``agents``); nothing in the package imports it
(tests/test_layers.py checks).
"""
