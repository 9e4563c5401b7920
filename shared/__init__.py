"""EZ3D's common code: the wire protocol, topics, bus helpers, settings, names and file formats.

Imported as ``ez3d.shared`` (this folder is mapped there by pyproject.toml). Nothing here
depends on a service; every service depends on this.
"""
