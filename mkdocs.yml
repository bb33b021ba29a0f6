site_name: ocpkit
site_description: Musculoskeletal optimal control in Python (implicit dynamics, direct collocation, IPOPT, plugins)
repo_url: ""
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - content.code.copy

nav:
  - Home: index.md
  - User guide: guide.md
  - Task files: tasks.md
  - Transcriptions: transcriptions.md
  - Parameter studies: studies.md
  - Pipelines: pipelines.md
  - Writing plugins: plugins.md
  - Hooks: hooks.md
  - The runMaD model: runmad.md
  - Your own model: own-model.md
  - Moco 2-D walking: moco2d.md
  - Moco 3-D walking: moco3d.md
  - Benchmarks: benchmarks.md
  - API reference: api.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src, plugins]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
