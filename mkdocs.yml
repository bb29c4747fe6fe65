site_name: gearjax
site_description: Nonlinear dynamics of a spur gear pair, in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The model: model.md
  - Guides:
      - Engine: engine.md
      - Sections and NPM: sections.md
      - Stability: stability.md
      - Bifurcation and sweeps: bifurcation.md
      - Basins: basins.md
      - From the drawing (geometry): geometry.md
      - Continuation and dendrogram: continuation.md
      - Safe operating zones (design): design.md
      - Shocks and transients: transients.md
      - Identification: identification.md
      - Diagnosis from rig records: diagnosis.md
      - Bearings with clearance (multi-DOF): multidof.md
      - Scaling out: scaling.md
  - Architecture:
      - Layers and the seam: architecture.md
      - Write a new system: new_system.md
  - API reference:
      - Overview: api/index.md
      - Model and gear pair: api/model.md
      - Systems: api/systems.md
      - Multi-DOF clearance systems: api/multidof.md
      - Engine: api/engine.md
      - Sections: api/sections.md
      - Stability: api/stability.md
      - Bifurcation and files: api/bifurcation.md
      - Basins: api/basins.md
      - Continuation and tracking: api/continuation.md
      - Design: api/design.md
      - Identification: api/identification.md
      - Figures (gj.plot): api/plot.md
      - Command line: api/cli.md
      - Internal API (gearjax.internal): api/internal.md
  - Performance: performance.md
  - Seed reproduction: report_seed.md
exclude_docs: |
  *.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
