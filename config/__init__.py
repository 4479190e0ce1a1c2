"""The bundled YAML configuration (this folder), shipped as package ``autopilot._bundled_config``.

Only a marker so that setuptools, editable installs and ``importlib.resources`` treat the folder
as a package; ``autopilot.config.config_file`` reads the files.
"""
