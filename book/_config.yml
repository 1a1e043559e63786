# Jupyter Book 1.x configuration. The book is built by `kincal reproduce` from the
# notebooks that papermill has already executed: the build never executes anything.
title: "kincal — calibrating the Kawasaki RS10N with Kalman and particle filters"
author: "kincal developers"
copyright: "2026"
only_build_toc_files: true

execute:
  execute_notebooks: "off"

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution

bibtex_bibfiles:
  - references.bib

html:
  use_repository_button: false
  use_issues_button: false
  home_page_in_navbar: true

sphinx:
  extra_extensions:
    - sphinx_exercise
  local_extensions:
    local_mathjax: _ext
  config:
    bibtex_reference_style: author_year
    nb_merge_streams: true
    suppress_warnings: ["mystnb.unknown_mime_type"]
    html_last_updated_fmt: ""
