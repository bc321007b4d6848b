"""Experiment runner: grids of scenarios x N x backends, results table, reports, recommendation.

The modules, in the order a run goes through them:

* :mod:`~qpwash.runner.grid` (with :mod:`~qpwash.runner.gridvalues` and
  :mod:`~qpwash.runner.gridscenario`): grid files, validated into jobs;
* :mod:`~qpwash.runner.jobs`: one run as a serialisable record with a stable key;
* :mod:`~qpwash.runner.sandbox` and :mod:`~qpwash.runner.child`: each job in its
  own process, with its time and memory limits enforced;
* :mod:`~qpwash.runner.table1`: the measurements of the paper's Table 1;
* :mod:`~qpwash.runner.execute`: the grid run, locally or on Dask, with a progress bar;
* :mod:`~qpwash.runner.journal` and :mod:`~qpwash.runner.results`: the journal
  (resume) and the tidy table (CSV and Parquet);
* :mod:`~qpwash.runner.aggregate`: qpbenchmark's aggregation (instances, test set,
  shifted geometric means);
* :mod:`~qpwash.runner.report`, :mod:`~qpwash.runner.report_table1`: Markdown and PNG;
* :mod:`~qpwash.runner.recommend`: the fastest reliable backend for a size;
* :mod:`~qpwash.runner.cli`: ``qpwash run``, ``qpwash report``, ``qpwash recommend``.

Nothing is imported here, so that a job's child process starts with only what it needs.
"""

__all__: list[str] = []
