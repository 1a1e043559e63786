format: jb-book
root: intro
parts:
  - caption: The memoir, re-run
    chapters:
      - file: notebooks/03_particle_filters
