site_name: sdsef
site_description: Globally stable motion policies from a few demonstrations (Euclideanizing Flows)
docs_dir: docs
strict: true
theme:
  name: mkdocs
exclude_docs: |
  _ext/
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
nav:
  - Home: index.md
  - Guide:
      - LASA: guide/lasa.md
      - Your own robot data: guide/robot-data.md
      - Pose skills: guide/pose.md
      - The numpy runtime: guide/runtime.md
      - Deploy in C: guide/c-export.md
      - Simulate: guide/sim.md
      - Sweeps and clusters: guide/sweeps.md
      - Obstacles: guide/obstacles.md
      - The stability certificate: guide/certificate.md
      - The command line: guide/cli.md
      - Untrusted files: guide/security.md
  - Reference:
      - Overview: reference/index.md
      - sdsef: reference/sdsef.md
      - sdsef.runtime: reference/sdsef.runtime.md
      - sdsef.data: reference/sdsef.data.md
      - sdsef.model: reference/sdsef.model.md
      - sdsef.analysis: reference/sdsef.analysis.md
      - sdsef.training: reference/sdsef.training.md
      - sdsef.export_c: reference/sdsef.export_c.md
      - sdsef.sim: reference/sdsef.sim.md
      - sdsef.parallel: reference/sdsef.parallel.md
      - sdsef.sweep: reference/sdsef.sweep.md
      - sdsef.core: reference/sdsef.core.md
  - Design:
      - Mathematics: design/mathematics.md
      - Architecture: design/architecture.md
      - Defaults: design/defaults.md
      - Off the demos: design/off-the-demos.md
      - Far field: design/far-field.md
      - Training speed: design/training-speed.md
      - Runtime and tables: design/runtime-and-tables.md
      - Certificate: design/certificate.md
      - Robot data: design/robot-data.md
      - Pose: design/pose.md
      - C export: design/c-export.md
      - Obstacles: design/obstacles.md
      - Sim: design/sim.md
      - Cluster: design/cluster.md
      - Security: design/security.md
      - Benchmarks: design/benchmarks.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # The docstrings are reST-flavoured prose (:func: roles, math in Unicode), not a
            # sectioned style: no style parser, and docs/_ext/rest_docstrings.py turns roles into
            # cross-references and doctests into code blocks before Markdown reads them.
            docstring_style: null
            extensions:
              - docs/_ext/rest_docstrings.py:RestDocstrings
            show_source: false
            show_submodules: true
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
