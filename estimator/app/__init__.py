"""Stage 4, the application: the pipeline that joins the stages, batches and plots.

- :mod:`estimator.app.pipeline` -- one recording to one tension estimate
- :mod:`estimator.app.batch` -- folders of recordings, sequences, tracking and the results table
- :mod:`estimator.app.plots` -- spectrum and tension-track figures

The command-line tools that drive it live in :mod:`estimator.cli`.
"""
