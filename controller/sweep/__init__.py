"""``strata sweep``: a grid of trainings and episodes (training seeds x exploration
budgets x learner settings x targets x strategies), each a pure seeded task, run in
this process or on a Dask cluster, cached by content hash, summarised with Wilson
intervals and learning-curve figures (``docs/sweeps.md``).

- :mod:`controller.sweep.config`: the sweep file (``[sweep]``, ``[budgets]``,
  ``[settings.NAME]``, ``[episodes]``), checked by the one coercer;
- :mod:`controller.sweep.tasks`: the two pure task functions and their content keys;
- :mod:`controller.sweep.engine`: the plan, the cache, the executors, progress;
- :mod:`controller.sweep.report`: ``sweep.json``, ``sweep.md`` and the figures.
"""
