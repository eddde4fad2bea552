"""Stage 4, the application: the pipeline that joins the stages, batches and plots.

- :mod:`estimator.app.pipeline` -- one recording to one tension estimate
- :mod:`estimator.app.sequences` -- which recordings are one tightening sequence (manifests, rules)
- :mod:`estimator.app.batch` -- many recordings: estimates, tracking per sequence, progress
- :mod:`estimator.app.cluster` -- the same batch on a Dask cluster (``--scheduler``)
- :mod:`estimator.app.results` -- the results CSV and the JSON of ``estimate-tension``
- :mod:`estimator.app.plots` -- spectrum and tension-track figures

The command-line tools that drive it live in :mod:`estimator.cli`.
"""
