site_name: maglev-control
site_description: Levitation control of EMS maglev vehicles under time delay and disturbances
docs_dir: docs
site_dir: site
repo_url: ""
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - API reference:
      - Simulation (engine, results, metrics): api/simulation.md
      - Controllers and plants: api/controllers.md
      - Delays and the CAN bus: api/delays.md
      - Analysis (margins, frequency domain): api/analysis.md
      - Sweeps and tuning: api/studies.md
      - Deployment (C export) and the bench: api/deploy.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              # controllers take their parameters as **params: the class documents them
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
