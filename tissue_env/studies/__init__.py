"""Studies and benchmarks: the code behind ``scripts/``.

One module per study (``fig3_invasion``, ``work_precision``, ``stability``,
...), per benchmark (``bench_sim``, ``bench_threads``, ``bench_sweep``,
``cold_start``, ``throughput``, ``leaderboard``) and per training driver
(``train_sb3``, ``train_multiagent``, ``train_rllib``, ``zoo``).  A study has the same shape throughout:
``parse_args(argv)`` builds its command line with
:func:`tissue_env.studies.cli.parser`, ``run_study(args)`` does the work and
writes its report with :mod:`tissue_env.studies.report`, and
``main(argv=None)`` is both (the training drivers have ``main`` only).  The
files in ``scripts/`` only call ``main``.  docs/studies.md lists them all.

This is the top layer of the package: it imports the simulator, the
environments and ``agents``; nothing below imports it.
"""
