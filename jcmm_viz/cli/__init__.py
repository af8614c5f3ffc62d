"""The ``jcmm-viz`` command line: one module per command, shared options in ``options``."""
