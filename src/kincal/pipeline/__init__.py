"""The main job: execute the chapter notebooks with papermill, then build the book.

A *run* is one folder holding everything one execution produced::

    RUN/
      index.html                 what a person opens: parameters, command line, links
      run.json                   what ran, with which parameters, how long, from where
      notebooks/<name>.ipynb     executed notebooks (what the book renders)
      results/<name>/            tables, figures and metrics each notebook wrote
      book/_build/html/          the book of this run; book.pdf, the whole book as one PDF

:func:`kincal.pipeline.run.reproduce` makes one, in named stages: the plan, the parameters'
checks, papermill, the book, the record (one module each).
"""
