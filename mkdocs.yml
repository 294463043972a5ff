# The user documentation and the API reference (generated from the docstrings by mkdocstrings).
# Build: .venv/bin/mkdocs build --strict (warnings are errors; .ci/run builds it), serve: mkdocs serve.
site_name: snn_cl
site_description: Continual people detection from event-camera data with a convolutional SNN trained by STDP
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            # the types of array-like arguments (numpy or torch, a path or a str) are given in the
            # argument's prose, not always as an annotation: griffe need not ask for one
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Quickstart: tutorial/quickstart.md
  - Extending: extending.md
  - The model: model.md
  - Equations: equations.md
  - Event files: events.md
  - snnTorch, Norse, tonic, dv-processing: interop.md
  - Data: data.md
  - Labels: labels.md
  - Evaluation: eval.md
  - Baselines: baselines.md
  - Emulator: emulator.md
  - Assets: assets.md
  - API reference:
      - snn_cl.learn: api/learn.md
      - snn_cl.nn: api/nn.md
      - snn_cl.events: api/events.md
      - snn_cl.data: api/data.md
      - snn_cl.eval: api/eval.md
      - snn_cl.labels: api/labels.md
  - Lab notebook:
      - Results: lab/results.md
      - Decisions: lab/decisions.md
      - Measurements: lab/measurements.md
