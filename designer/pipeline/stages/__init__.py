"""Pipeline stages (one module each; see :mod:`designer.pipeline.registry`)."""
