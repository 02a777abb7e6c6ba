# The documentation site: `make docs` (mkdocs build --strict, offline). Pages are docs/*.md.
site_name: mmlab
site_description: A control lab for a mobile manipulator (Pioneer 3-AT base, Katana arm), after a 2015 thesis
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
  highlightjs: false   # highlight.js comes from a CDN: without it the pages load nothing from another host
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Architecture: architecture.md
  - Command line: cli.md
  - Console: console.md
  - REST API: rest.md
  - Classroom: classroom.md
  - Models: models.md
  - Simulation: simulation.md
  - Hardware: hardware.md
  - Studies: studies.md
  - Interop: interop.md
  - Benchmarks: benchmarks.md
  - Tests and CI: testing.md
  - The suite: suite.md
  - Topics:
      - Science: science.md
      - Coupling: coupling.md
      - Chapter 4: chapter4.md
      - Identification: identification.md
      - Custom laws: custom_law.md
      - Reliability: reliability.md
  - API reference: api.md
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false  # pydantic models document their fields as parameters of __init__(**data)
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
