"""The ``designer run`` pipeline: stages, context, runner and atomic outputs."""
