site_name: richpref
site_description: Learning reward weights from rich queries (Basu, Singhal, Dragan, HRI 2018).
repo_url: https://github.com/richpref/richpref
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
extra_javascript:
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
nav:
  - Getting started: index.md
  - Install: install.md
  - Tutorials:
      - Your own simulator: tutorials/own-simulator.md
      - A Gymnasium environment: tutorials/gymnasium.md
      - A study with participants: study.md
      - Reproducing the paper: experiments.md
  - The paper, equation by equation: paper.md
  - Domains:
      - The driving domain: driving.md
      - Domains beyond driving: domains.md
  - Findings: findings.md
  - Benchmarks: benchmarks.md
  - Design: design.md
  - The authors' code: authors-code.md
  - API reference:
      - richpref.learning: api/learning.md
      - richpref.domains: api/domains.md
      - richpref.driving: api/driving.md
      - richpref.experiments: api/experiments.md
      - richpref.study: api/study.md
      - Errors, extras, compilation: api/errors.md
not_in_nav: |
  paper-scale/*
exclude_docs: |
  _ext/
