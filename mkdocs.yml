# The documentation site: `mkdocs build --strict` (the `docs` extra; .ci/run builds it).
site_name: mrpp-geognn
site_description: >-
  Learned multi-robot path planning with geometric graph neural networks: a fast
  PettingZoo lidar-robot environment, an exact expert, GNN policies and the paper's tables.
docs_dir: docs
site_dir: build/site  # build/ is gitignored
strict: true
exclude_docs: |
  _ext/
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  # docs/results/*.md include the narrative of each results folder, results/<name>/REPORT.md
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
validation:
  # every link of a page must resolve to a page or file of the site (strict fails otherwise)
  links:
    not_found: warn
    anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings are reStructuredText-flavoured prose (no :param: fields):
            # rendered as Markdown, with Sphinx roles turned into code spans by
            # docs/_ext/rst_roles.py.
            docstring_style: null
            extensions:
              - docs/_ext/rst_roles.py
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_submodules: false
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
nav:
  - Home: index.md
  - Environment: environment.md
  - Data sets: datasets.md
  - Policies: policies.md
  - Behaviour cloning: training.md
  - Evaluation and the paper's tables: evaluation.md
  - DAgger: dagger.md
  - RL fine-tuning: rl.md
  - Command line: cli.md
  - Benchmarks: benchmarks.md
  - Measured results:
      - results/index.md
      - cpu preset: results/cpu.md
      - quick preset: results/quick.md
      - Neighbour signal: results/neighbour_signal.md
      - DAgger: results/dagger.md
      - RL fine-tuning: results/finetune_gain.md
      - The training return: results/rl_control.md
      - First release's fine-tuning: results/finetune_first_release.md
      - Augmentation: results/augment_walls.md
      - "Communication (walls-grid)": results/communication.md
      - "Information ceiling (walls)": results/ceiling_walls.md
      - "Learning curves (walls)": results/curves_walls.md
      - "Holds and deadlocks (safe execution)": results/execution.md
      - "Trail memory under BC (walls-grid)": results/memory.md
      - "Closed loop: DAgger at budget": results/closed_loop.md
      - Speed: results/speed.md
  - Development: development.md
  - Changelog: changelog.md
  - API reference:
      - api/index.md
      - mrpp_env: api/env.md
      - mrpp_env.datasets: api/datasets.md
      - mrpp_agents: api/agents.md
      - mrpp_agents.policies: api/policies.md
      - mrpp_agents.nn: api/nn.md
      - mrpp_agents.bc: api/bc.md
      - mrpp_agents.data: api/data.md
      - mrpp_agents.evaluation: api/evaluation.md
      - mrpp_agents.runs: api/runs.md
      - mrpp_agents.dagger: api/dagger.md
      - mrpp_agents.rl: api/rl.md
      - mrpp_agents.frozen: api/frozen.md
      - mrpp_agents.export: api/export.md
      - mrpp_agents.bench: api/bench.md
      - mrpp_agents.cli: api/cli.md
