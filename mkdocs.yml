site_name: zmpguard
site_description: Invariance-controlled ZMP balance for legged robots, compiled from CasADi models to C
repo_name: zmpguard
docs_dir: docs
site_dir: build/site
theme:
  name: readthedocs
  navigation_depth: 3
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
  - attr_list
  - mkdocs-click
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [build/docs-src]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            docstring_style: google
            show_if_no_docstring: false
            filters: ["!^_"]
nav:
  - Home: index.md
  - Install: install.md
  - The demo: demo.md
  - "Bring your own robot":
      - Robot descriptions and URDF import: robots.md
      - Scenario files: scenarios.md
      - "3-D: a humanoid on one foot": spatial.md
  - Plug the controller into your loop: loop.md
  - Python: python.md
  - Studies:
      - Balance margins, Monte Carlo, Dask: studies.md
      - Robustness: robustness.md
      - Watching a run: figures.md
  - The method:
      - Derivations: method.md
      - Several constraints at once: constraints.md
      - Rigid actuators: rigid.md
      - Motors that saturate: motors.md
      - Failure criterion and capture: failure.md
      - The backup step: backup.md
  - Generated builds and the standalone C controller: builds.md
  - Verification: verification.md
  - Performance: performance.md
  - Bad input: bad-input.md
  - Developing zmpguard: development.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
