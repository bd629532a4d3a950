site_name: navjax
site_description: UAV navigation through dense and moving obstacle fields with deep RL, end to end in JAX
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
    - search.suggest
    - toc.follow

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_if_no_docstring: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guide:
      - The method (SPEC): method.md
      - The environment: environment.md
      - Training and configs: training.md
      - Evaluation and suites: evaluation.md
      - Generalisation: generalisation.md
      - The paper's reproduction: reproduction.md
      - The paper's own budget: paper-protocol.md
      - Speed: speed.md
      - Reliability: reliability.md
      - Many machines: cluster.md
  - Interoperability:
      - Gymnasium: gymnasium.md
      - Peers (SB3, SBX): peers.md
      - ONNX: onnx.md
      - MJX quadrotor: mjx.md
  - Development:
      - Tests and CI: tests.md
      - Architecture: architecture.md
  - API reference:
      - api/index.md
      - Base: api/base.md
      - Environment: api/env.md
      - Learners: api/agents.md
      - Evaluation: api/evaluation.md
      - Training: api/training.md
      - Interop: api/interop.md
