"""The studies behind ``docs/studies/`` (training data only, unless a script says otherwise):
``python -m bench.studies.<script> --help`` from the repository root."""
