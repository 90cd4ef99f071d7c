"""Backbones (local feature extractors), one module each; the shared base class is :mod:`.base`."""
