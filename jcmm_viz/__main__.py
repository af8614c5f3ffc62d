"""``python -m jcmm_viz``: the ``jcmm-viz`` command, for an environment without its script."""

from jcmm_viz.cli.main import main

main()
