site_name: jaxmotion
site_description: Differentiable, batched G1 quartic rational spline motions in JAX
repo_url: https://github.com/jaxmotion/jaxmotion
strict: true
exclude_docs: |
  griffe_roles.py

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default

markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - tables

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["notebooks/*.ipynb"]
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_bases: true
            members_order: source
            filters: ["!^_"]
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Guides:
      - Conventions: guides/conventions.md
      - Pair status and degenerate data: guides/status.md
      - Tangent estimates: guides/estimates.md
      - Tuning: guides/tuning.md
      - Time: guides/time.md
      - Collision queries: guides/contact.md
      - Files, command line, plots: guides/files.md
      - Working with trajectory files: guides/trajectories.md
      - Bad input: guides/bad-input.md
      - Precision: guides/precision.md
      - Speed and scaling: guides/speed.md
  - Theory: theory.md
  - Notebooks:
      - Paper figures: notebooks/01_paper_figures.ipynb
      - Asymptotics: notebooks/02_asymptotics.ipynb
      - Real-data tuning: notebooks/03_real_data_tuning.ipynb
      - Batch timings: notebooks/04_batch_timings.ipynb
      - First contact: notebooks/05_first_contact.ipynb
      - Retiming: notebooks/06_retiming.ipynb
      - IMU-style derivatives: notebooks/07_imu_derivatives.ipynb
  - API reference:
      - Construction: api/construction.md
      - Tuning: api/tuning.md
      - Time: api/time.md
      - Diagnostics and precision: api/diagnostics.md
      - Collision queries: api/contact.md
      - Files: api/files.md
      - Quaternions: api/quaternions.md
      - Plots: api/plot.md
  - Results: results.md
  - Architecture: architecture.md
