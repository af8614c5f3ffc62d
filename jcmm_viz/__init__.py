"""jcmm-viz: the Joint-Chain Motion Model arm tracker and its Rerun visual debugger."""

__version__ = "0.1.0"
