# The docs site: `pip install -e '.[docs]'`, then `mkdocs serve` (or `mkdocs build --strict`, which
# tests/test_docs.py runs, so a broken link, a missing page or an API entry that no longer exists fails CI).
site_name: tissue_env
site_description: Mechanics-based therapy control on a Self-Propelled Voronoi tissue, as Gymnasium and PettingZoo environments
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo

# The docs pages link the study reports as ../results/NAME (right on GitHub, outside docs_dir for mkdocs):
# the hook adds the files of results/ to the site under results/ and points those links there.
hooks:
  - scripts/mkdocs_hooks.py

# the reports are reached through the pages' links, not listed in the nav
not_in_nav: |
  /results/

validation:
  links:
    not_found: warn
    anchors: warn

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - scripts/mkdocs_hooks.py:SphinxRoles
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Environments: envs.md
  - Therapy tasks: tasks.md
  - Benchmark: benchmark.md
  - Where things stand: results.md
  - Offline RL: offline.md
  - Simulator: simulator.md
  - Numerics: numerics.md
  - Speed: speed.md
  - Studies: studies.md
  - The paper, reproduced: report.md
  - Ray: ray.md
  - Trust: trust.md
  - API reference:
      - tissue_env.sim: api/sim.md
      - tissue_env.envs: api/envs.md
      - tissue_env.evaluation: api/evaluation.md
      - agents: api/agents.md
      - tissue_env.offline: api/offline.md
      - tissue_env.training: api/training.md
