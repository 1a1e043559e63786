format: jb-book
root: intro
parts:
  - caption: The memoir, re-run
    chapters:
      - file: notebooks/02_kalman_filters
