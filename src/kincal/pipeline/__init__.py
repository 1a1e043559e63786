"""The main job: execute the chapter notebooks with papermill, then build the book.

A *run* is one folder holding everything one execution produced::

    RUN/
      index.html                 what a person opens: parameters, command line, links
      run.json                   what ran, with which parameters, how long, from where
      notebooks/<name>.ipynb     executed notebooks (what the book renders)
      results/<name>/            tables, figures and metrics each notebook wrote
      book/_build/html/          the book of this run; book.pdf, the whole book as one PDF

The modules, in the order a run uses them: :mod:`~kincal.pipeline.plan` (which notebooks run:
``notebooks/*.ipynb`` and ``notebooks/runs.toml``), :mod:`~kincal.pipeline.parameters` (what each
notebook accepts, checked before anything runs), :mod:`~kincal.pipeline.execution` (papermill,
several notebooks at once), :mod:`~kincal.pipeline.book` (assembling, building and printing the
book), :mod:`~kincal.pipeline.record` (``run.json``, ``index.html``, the last complete run) and
:mod:`~kincal.pipeline.run` (:func:`~kincal.pipeline.run.reproduce`, as named stages).
"""
