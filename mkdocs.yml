site_name: armjax
site_description: A JAX-native PPO trainer for industrial robot arms in MuJoCo
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
# build-time Python: the configuration reference from the config dataclasses,
# the presets and the benchmark report included from the repository
hooks:
  - docs/hooks/config_reference.py
  - docs/hooks/includes.py
exclude_docs: |
  hooks/
markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tasks:
      - Overview: tasks/index.md
      - arm_reach: tasks/arm_reach.md
      - arm_reach_obstacles: tasks/arm_reach_obstacles.md
      - arm_reach_obstacles_robust: tasks/arm_reach_obstacles_robust.md
      - arm_reach_workspace: tasks/arm_reach_workspace.md
      - arm_reach_obstacles_workspace: tasks/arm_reach_obstacles_workspace.md
      - arm_track: tasks/arm_track.md
      - arm_track_workspace: tasks/arm_track_workspace.md
  - Configuration: configuration.md
  - Action spaces: action-spaces.md
  - Physics backends: physics.md
  - Your own arm: own-arm.md
  - Planning: planning.md
  - Deployment: deployment.md
  - Cluster scale: cluster.md
  - Benchmarks:
      - Overview: benchmarks.md
      - Report: benchmarks/report.md
  - Glossary: glossary.md
