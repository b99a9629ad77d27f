"""Studies and benchmarks: the code behind ``scripts/``.

One module per study (``fig3_invasion``, ``work_precision``, ``stability``,
...), per benchmark (``bench_sim``, ``bench_threads``, ``bench_sweep``) and per
training driver (``train_sb3``, ``train_multiagent``, ``train_rllib``,
``training_table``).  Each has the same shape: ``parse_args(argv)`` builds its
command line with :func:`tissue_env.studies.cli.parser`, ``run(args)`` does the
work and writes its report with :mod:`tissue_env.studies.report`, and
``main(argv=None)`` is both.  The files in ``scripts/`` only call ``main``.

This is the top layer of the package: it imports the simulator, the
environments and ``agents``; nothing below imports it.
"""
