site_name: posehmm
site_description: Hierarchical Bayesian (adversarial) hidden Markov models of human motion, in JAX
# Built in CI by `.ci/run` with `mkdocs build --strict --site-dir "$(mktemp -d)"`: no network, and
# griffe reads the sources statically (nothing is imported, no JAX computation runs).
docs_dir: docs
strict: true
use_directory_urls: false
# docs/_ext/ holds build code, not pages (the other two patterns are MkDocs' defaults).
exclude_docs: |
  .*
  /templates/
  /_ext/

theme:
  name: mkdocs
  navigation_depth: 3
  # Code is highlighted at build time by Pygments (pymdownx.highlight) instead of highlight.js,
  # which this theme would load from a CDN: the built site needs no network either.
  highlightjs: false
extra_css:
  - css/pygments.css

nav:
  - Home: index.md
  - Architecture: architecture.md
  - Cross-subject generalisation: cross_subject.md
  - Trajectories (dynamic features): trajectories.md
  - Adversarial learning (HHMM-A): adversarial.md
  - Gap filling (posehmm fill): fill.md
  - API reference:
      - Foundation: api/foundation.md
      - Parameters: api/params.md
      - Inference engine: api/engine.md
      - Priors: api/priors.md
      - Learning: api/learn.md
      - Models and registry: api/models.md
      - Baselines: api/baselines.md
      - Data and datasets: api/data.md
      - Metrics and experiments: api/metrics.md
      - Visualisation: api/viz.md
      - Command line: api/cli.md

markdown_extensions:
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # reST roles (:class:, :math:, ...), `.. math::` and `::` blocks -> Markdown, at load time.
            extensions:
              - docs/_ext/rest_docstrings.py:RestDocstrings
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
              # Returns: sections are prose (one value, or a tuple described in words), not one
              # "name: description" item per line.
              returns_multiple_items: false
              # Some Args: entries document several parameters at once ("a, b: ..."), which
              # griffe reports as unknown, untyped parameters; types come from the annotations.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            allow_inspection: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            show_if_no_docstring: false
            heading_level: 2
