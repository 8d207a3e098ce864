"""epsrig: EPS test-rig software."""
__version__ = "0.1.0"
