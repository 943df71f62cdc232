site_name: prefdata
site_description: Offline, reproducible preference datasets, reward learning (with MCP mixup) and evaluation for preference-based RL
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, search.highlight, content.code.copy]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
markdown_extensions:
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
exclude_docs: |
  archive/
  *.py
  *.sh
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guides:
      - Segment pools: pools.md
      - Teachers: teachers.md
      - Dataset format: format.md
      - Importers: importers.md
      - Labelling by hand: annotate.md
      - Reward learning: reward_learning.md
      - Methods: methods.md
      - Evaluation: evaluation.md
      - Reliability: reliability.md
      - Sweeps: sweeps.md
      - reward-bench: reward-bench.md
      - Online fine-tuning: pebble.md
  - Results:
      - Robustness offline: results.md
      - Leaderboard: leaderboard.md
      - "Policy check: the verdict": results/policy-check.md
      - "Policy check: walker's zero rerun": results/policy-check-walker/zero-rerun.md
      - "reward-bench quick: PEBBLE reproduced": results/reward-bench-quick-pebble/report.md
      - "Online: Figure 2, walker": results/online/figure2-walker.md
      - "Online: MCP": results/online/figure2-walker-mcp.md
      - "Online: co-teaching": results/online/figure2-walker-coteach.md
      - "Online: fine-tuning from an offline reward": results/online/finetune-walker.md
      - "Online: the first target": results/online/target1-walker.md
      - "Sweep: MCP's beta, small": sweeps/beta-grid-small-table.md
  - Design:
      - Architecture: architecture.md
      - Performance: performance.md
  - API reference:
      - prefdata: api/prefdata.md
      - reward_learning: api/reward_learning.md
      - eval: api/eval.md
      - prefdata.rl: api/rl.md
      - bench: api/bench.md
