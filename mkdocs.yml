site_name: boomsim
site_description: A MuJoCo-backed testbed for energy-saving motion control of hydraulic arms with programmable valves
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenarios:
      - Writing a scenario: scenarios.md
      - Every field: reference/fields.md
  - Controllers: controllers.md
  - Sweeps and Dask: sweeps.md
  - Gymnasium: gymnasium.md
  - FMI co-simulation: fmi.md
  - Recordings: recordings.md
  - Output files: output.md
  - The plant: plant.md
  - ARC derivation: arc-derivation.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - Limits: limits.md
