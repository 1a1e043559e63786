# Table of contents (Jupyter Book 1). Notebooks are listed as notebooks/<name>: the pipeline
# (kincal reproduce) puts the papermill-executed notebooks in notebooks/ beside these pages.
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
          - file: notebooks/04_rs10n_experiments_student_t
            title: The experiments under Student-t noise
  - caption: Beyond the memoir
    chapters:
      - file: notebooks/05_identifiability
      - file: notebooks/06_monte_carlo
  - caption: Using kincal
    chapters:
      - file: own_arm
  - caption: Course exercises
    chapters:
      - file: exercises/01_dh
      - file: exercises/02_kalman
      - file: exercises/03_particles
      - file: exercises/04_experiments
      - file: teachers
  - caption: Reference
    chapters:
      - file: glossary
      - file: equations
      - file: api
      - file: errata
      - file: bibliography
