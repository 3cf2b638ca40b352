# The documentation site: `.venv/bin/mkdocs build --strict` writes it to site/ (open
# site/index.html from disk). The API reference pages are generated at build time from the
# package tree by scripts/mkdocs_hooks.py, so a new module appears without editing this file;
# the notebooks in notebooks/ are executed at their smoke size during the build.
site_name: torch-ising
site_description: Batched Boltzmann-machine (Ising) controllers that adapt to criticality, in PyTorch
docs_dir: docs
site_dir: site
use_directory_urls: false   # a static site that opens from disk
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - scripts/mkdocs_hooks.py

plugins:
  - search
  - autorefs:
      resolve_closest: true
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: !ENV [TORCH_ISING_DOCS_EXECUTE, true]   # false: render without running (faster previews)
      allow_errors: false   # a failing cell fails the build
      cache: false          # always run against the library as it is now
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # the signature carries the types
            docstring_section_style: list
            scoped_crossrefs: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: true
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.details

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Install: install.md
  - First run: first-run.md
  - The paper's protocol: protocol.md
  - Extending: extending.md
  - Architecture: architecture.md
  - Notebooks:
      - Quickstart: notebooks/01_quickstart.ipynb
      - Isolated networks: notebooks/02_isolated_networks.ipynb
      - Extending: notebooks/03_extending.ipynb
      - The authors' agents: notebooks/04_authors_agents.ipynb
      - Boltzmann machines on data: notebooks/05_boltzmann_machines_on_data.ipynb
  - The report: report.md
  - Paper results: paper-results/report.md
  - Beyond the paper: beyond-paper/report.md
  # "API reference" is appended by scripts/mkdocs_hooks.py, one page per subpackage
