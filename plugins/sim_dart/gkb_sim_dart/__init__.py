"""gkb-sim-dart: the DART physics backend of gkb, as a plugin (entry point ``dart``)."""

__version__ = "0.1.0"
