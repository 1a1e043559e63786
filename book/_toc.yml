format: jb-book
root: intro
parts:
  - caption: The memoir, re-run
    chapters:
      - file: notebooks/04_rs10n_campaign
