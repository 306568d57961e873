site_name: bikefmu
site_description: The Whipple bicycle and its steering control as FMI 2.0 co-simulation components
docs_dir: docs
strict: true
# the generator of the reference pages is not a page
exclude_docs: |
  gen_reference.py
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
  - pymdownx.superfences
extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - The main job: tutorials/main-job.md
      - A latency study: tutorials/latency-study.md
      - A Monte-Carlo study: tutorials/monte-carlo.md
      - The FMUs in other tools: tutorials/other-tools.md
      - Scripting: tutorials/scripting.md
  - How-to:
      - Parameter sets: how-to/parameter-sets.md
      - Change a scenario: how-to/scenarios.md
      - Run on a Dask cluster: how-to/dask-cluster.md
      - Export the plant to Modelica: how-to/modelica.md
      - Run the tests: how-to/testing.md
  - Reference:
      - Command line: reference/cli.md
      - Scenario file: reference/scenario-file.md
      - Study file: reference/study-file.md
      - FMU variables: reference/variables.md
      - The FMUs: reference/fmus.md
      - Co-simulation master: reference/master.md
      - Stability analysis: reference/analyze.md
      - Python API: reference/api.md
      - Source layout: reference/layout.md
  - Results:
      - The uncertainty study: results/uncertainty-study.md
      - Benchmarks: results/benchmarks.md
      - Mutation testing: results/mutation-testing.md
  - Theory: theory.md
