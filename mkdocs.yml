# The documentation site: `mkdocs build --strict` (tests/test_docs_site.py builds it) or
# `mkdocs serve`. The pages are docs/*.md; docs/api.md is rendered from the docstrings by
# mkdocstrings. Pages outside the nav (the studies, docs/results/) are built as well.
site_name: ropedyn
site_description: Learning and controlling rope dynamics from 50x50 masks
docs_dir: docs
site_dir: build/site  # ignored by git; the tests build into a temporary folder
strict: true
hooks:
  - mkdocs_hooks.py
theme:
  name: mkdocs

nav:
  - Architecture: architecture.md
  - Design conventions: design.md
  - Models: models.md
  - The centreline model: centreline.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Planning: planning.md
  - Simulator: simulator.md
  - Dataset format: dataset-format.md
  - Reproducing the paper: reproduce.md
  - Scaling out: scale-out.md
  - Faults and bad inputs: reliability.md
  - Planning study: planning-study.md
  - API reference: api.md
  - Studies: studies/index.md

validation:
  nav:
    omitted_files: info
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - attr_list

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            line_length: 100
            members_order: source
