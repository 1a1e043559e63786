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
    memoir_numbers: _ext
    kincal_api: _ext
    bib_author_year: _ext
    single_page: _ext  # the single-page build the PDF is printed from
  config:
    bibtex_reference_style: author_year
    bibtex_default_style: authoryear  # book/_ext/bib_author_year.py: "Kalman 1960", not "Kal60"
    nb_merge_streams: true
    suppress_warnings: ["mystnb.unknown_mime_type"]
    html_last_updated_fmt: ""
    html_context:
      default_mode: light  # without it the theme logs "invalid theme mode" on a reader's first page
    autodoc_member_order: bysource
    autodoc_typehints: description
    napoleon_google_docstring: false
    napoleon_use_rtype: false
    napoleon_use_ivar: true  # "Attributes" sections as fields: autodoc documents the attributes themselves
    # Memoir equations the book cites (in the glossary, to place a term) that kincal does not implement.
    memoir_equations_outside_scope:
      I.11: the inverse geometric model (kincal has no inverse kinematics)
      I.12: forward differential kinematics, the joint-velocity Jacobian
      I.13: inverse differential kinematics
      I.19: the forward dynamic model (calibration here is kinematic)
      I.20: the inverse dynamic model (calibration here is kinematic)
