# Table of contents (Jupyter Book 1). Notebooks are listed as notebooks/<name>: the pipeline
# (kincal reproduce) puts the papermill-executed notebooks in notebooks/ beside these pages.
# Extra runs of notebooks/runs.toml are not listed here: the pipeline adds a page for each,
# after its base notebook, when it assembles the book (kincal.pipeline.book.generated_toc).
format: jb-book
root: intro
parts:
  - caption: The memoir, re-run
    chapters:
      - file: notebooks/01_dh_modelling
      - file: notebooks/02_kalman_filters
      - file: notebooks/03_particle_filters
      - file: rs10n_experiments
        sections:
          - file: notebooks/04_rs10n_campaign
          - file: notebooks/04_rs10n_experiments
  - caption: Beyond the memoir
    chapters:
      - file: notebooks/05_identifiability
      - file: notebooks/06_monte_carlo
      - file: smc_sampler
  - caption: Using kincal
    chapters:
      - file: own_arm
      - file: notebooks/07_ur10_real_arm
      - file: notebooks/08_shop_floor
  - caption: Course exercises
    chapters:
      - file: exercises/01_dh
      - file: exercises/02_kalman
      - file: exercises/03_particles
      - file: exercises/04_experiments
      - file: exercises/05_identifiability
      - file: exercises/06_monte_carlo
      - file: exercises/07_real_arm
      - file: exercises/08_shop_floor
      - file: teachers
  - caption: Reference
    chapters:
      - file: glossary
      - file: equations
      - file: api
      - file: errata
      - file: bibliography
