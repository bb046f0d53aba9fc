# The documentation site: `make docs` builds it into site/ (strict: a broken link or a page
# missing from the navigation is an error); `mkdocs serve` previews it.
site_name: ionocraft
site_description: Simulator, nonholonomic analysis and model-based RL for the ionocraft flying robot
repo_url: https://github.com/ionocraft/ionocraft
edit_uri: ""
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/weather-night, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/weather-sunny, name: Light mode}
markdown_extensions:
  - tables
  - toc:
      permalink: true
      # GitHub's anchors, which the generated report's contents use
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight
exclude_docs: |
  *.py
  results/*/units/
  results/*/README.md
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Results: results.md
  - Using it:
      - Command line and the reproduction: usage.md
      - The simulator and its presets: simulator.md
      - The nonholonomic analysis: analysis.md
      - Model-based RL: mbrl.md
      - The yaw limit: yaw_limit.md
      - The onboard controller: distill.md
      - Commanded heading: heading.md
      - Unmodelled effects and robustness: robustness.md
  - Methods:
      - Definitions: definitions.md
      - Reproducibility: reproducibility.md
      - Performance: performance.md
  - API reference: api.md
