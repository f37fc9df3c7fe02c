# The generated API reference (signatures, types, defaults and docstrings of the public API):
# `.venv/bin/mkdocs build --strict` (CI builds it; a broken reference fails). The prose docs in
# docs/ are read on GitHub; this site holds the reference and links them.
site_name: optionrl
docs_dir: docs/reference
site_dir: outputs/site
strict: true
# The prose pages (docs/*.md, docs/recipes.md among them) link repository files and are read on
# GitHub; the site holds the reference only, so every link in it must resolve (strict).
nav:
  - Reference: index.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            # the docstrings document several parameters in one entry ("gamma, lmbda: ...") and
            # leave the types to the annotations, which the signature shows
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
