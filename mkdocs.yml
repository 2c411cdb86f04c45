site_name: jaxaero
site_description: Nonlinear control of aerial robots in pure JAX
docs_dir: docs
strict: true
# the checker of links and commands (python docs/check_docs.py) is a tool, not a page
exclude_docs: |
  check_docs.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocs-jupyter:
      include: ["tutorials/*.py"]
      execute: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              # the docstrings name shapes and units in prose; types live in the signatures' hints
              warn_missing_types: false
              # "a, b: ..." documents several parameters in one entry
              warn_unknown_params: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            show_if_no_docstring: false

nav:
  - Home: index.md
  - Tutorials:
      - "Ch. 2: models": tutorials/02_models.py
      - "Ch. 3: QSF of the slung load": tutorials/03_sls_qsf.py
      - "Ch. 3: geometric controller against the QSF": tutorials/03b_gc_vs_qsf.py
      - "Ch. 4: outer-loop QSF": tutorials/04_outer_qsf.py
      - "Ch. 5: I&I force control": tutorials/05_iandi.py
      - "Ch. 5: hexarotor free motion": tutorials/05a_hexarotor_free.py
      - "Ch. 6: PPO hover": tutorials/06_ppo.py
      - "Studies": tutorials/07_studies.py
      - "MJX software-in-the-loop": tutorials/07a_sitl_mjx.py
  - Results:
      - "Ch. 2: models": results/ch2.md
      - "Ch. 3: QSF": results/ch3.md
      - "Ch. 4: outer-loop QSF": results/ch4.md
      - "Ch. 5: I&I": results/ch5.md
      - "Ch. 6: deep RL": results/ch6.md
      - "Ch. 6: the authors' protocol": results/ch6_authors.md
      - "Studies": results/studies.md
      - "MJX validation": results/mjx.md
  - Guides:
      - LQR: lqr.md
      - Export: export.md
      - Scale-out: scale-out.md
      - Reliability: reliability.md
      - Contributing: CONTRIBUTING.md
  - API reference:
      - jaxaero.models: api/models.md
      - jaxaero.control: api/control.md
      - jaxaero.sim: api/sim.md
      - jaxaero.trajectories: api/trajectories.md
      - jaxaero.codegen: api/codegen.md
      - jaxaero.rl: api/rl.md
      - jaxaero.studies: api/studies.md
      - jaxaero.io: api/io.md
      - jaxaero.jaxpr: api/jaxpr.md
      - jaxaero.thesis: api/thesis.md
