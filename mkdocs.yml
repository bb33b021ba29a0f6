site_name: ocpkit
site_description: Musculoskeletal optimal control in Python (implicit dynamics, direct collocation, IPOPT, plugins)
repo_url: ""
docs_dir: docs
strict: true
validation:
  links:
    anchors: warn      # with strict: a link to a missing heading fails the build

theme:
  name: material
  features:
    - content.code.copy

nav:
  - Home: index.md
  - Getting started: guide.md
  - Concepts: concepts.md
  - Tutorials:
      - Your first task file: tutorials/first-task.md
      - Your own objective term: tutorials/own-term.md
      - Studies on a Dask cluster: tutorials/dask.md
      - Reading results in OpenSim: tutorials/opensim.md
      - Seeing the movement (viewer, glTF, Blender): viewer.md
      - Predictive walking with your own model: tutorials/predictive-walking.md
      - Your own OpenSim model: own-opensim-model.md
  - Plugin authors:
      - Writing plugins: plugins.md
      - Your own model component: own-component.md
      - Your own constraint: own-constraint.md
      - Testing your plugin: testing-plugins.md
  - Reference:
      - Task files: tasks.md
      - Models, terms, constraints, transcriptions: builtins.md
      - Command line: cli.md
      - Transcriptions: transcriptions.md
      - Energy models: energy.md
      - Parameter studies: studies.md
      - Pipelines: pipelines.md
      - Hooks: hooks.md
      - Errors and recovery: errors.md
      - The .osim reader: osim-reader.md
      - API: api.md
  - Applications:
      - Nitschke et al. 2020: nitschke2020.md
      - "Beyond the paper: optima, energy, speed, mesh": beyond.md
      - The runMaD model: runmad.md
      - Moco 2-D walking: moco2d.md
      - Moco 3-D walking: moco3d.md
      - Marker and GRF tracking: markertracking.md
      - PredSim's reference walking: predsim.md
  - Benchmarks: benchmarks.md
  - Design notes: design-notes.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - pymdownx.highlight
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
